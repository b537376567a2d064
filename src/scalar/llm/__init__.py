"""The LLM layer: providers, response cache, budget, and the client callers use.

``make_client("none")`` is None: every LLM-driven step must then fall back to its
non-LLM path. ``openai``/``anthropic`` are imported only when a provider is built, so
importing this package is cheap.
"""

from __future__ import annotations

import os
from pathlib import Path

from scalar.llm.base import (
    BudgetExceeded,
    Completion,
    LLMError,
    Message,
    OfflineMiss,
    OutputInvalid,
    Provider,
    ProviderError,
    Request,
    RetriesExhausted,
    TransientError,
    Usage,
)
from scalar.llm.budget import DEFAULT_PRICES, Budget, PhaseUsage
from scalar.llm.cache import ResponseCache, request_key
from scalar.llm.client import LLMClient
from scalar.llm.fake import ScriptedProvider
from scalar.llm.json_reply import extract_json
from scalar.llm.providers import (
    PLACEHOLDER_KEY,
    AnthropicProvider,
    OpenAIProvider,
    default_llm_spec,
    make_provider,
    parse_llm_spec,
)
from scalar.llm.registry import PROVIDERS, ProviderInfo, missing_key, provider_env_vars

__all__ = [
    "DEFAULT_PRICES",
    "AnthropicProvider",
    "Budget",
    "BudgetExceeded",
    "Completion",
    "LLMClient",
    "LLMError",
    "Message",
    "OfflineMiss",
    "OpenAIProvider",
    "OutputInvalid",
    "PROVIDERS",
    "ProviderInfo",
    "missing_key",
    "provider_env_vars",
    "PhaseUsage",
    "Provider",
    "ProviderError",
    "Request",
    "ResponseCache",
    "RetriesExhausted",
    "ScriptedProvider",
    "TransientError",
    "Usage",
    "default_llm_spec",
    "extract_json",
    "make_client",
    "make_provider",
    "parse_llm_spec",
    "request_key",
]


def make_client(
    spec: str,
    *,
    base_url: str | None = None,
    cache_path: str | Path | None = None,
    log_path: str | Path | None = None,
    offline: bool = False,
    budget_usd: float | None = None,
    temperature: float = 0.0,
    price_in: float | None = None,
    price_out: float | None = None,
    timeout_s: float = 60.0,
) -> LLMClient | None:
    """The client for an ``--llm`` spec, or None for ``"none"``.

    Raises ValueError (one line) for a bad spec or a missing key; offline replay needs
    no key, since it never calls the provider.
    """
    name, model = parse_llm_spec(spec)
    if name == "none" or model is None:
        return None
    api_key = None
    if offline and not os.environ.get(PROVIDERS[name].key_env):
        api_key = PLACEHOLDER_KEY  # offline: no call is made, so no key is needed
    provider = make_provider(name, model, base_url=base_url, api_key=api_key, timeout_s=timeout_s)
    return LLMClient(
        provider,
        cache=ResponseCache(cache_path) if cache_path is not None else None,
        log_path=log_path,
        budget=Budget(budget_usd, price_in=price_in, price_out=price_out),
        offline=offline,
        temperature=temperature,
    )
