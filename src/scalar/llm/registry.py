"""The LLM providers, named once: CLI name, environment variables, and the class.

Everything that needs to know about a provider reads it here: ``--llm`` parsing, the
CLI's key check, client construction, and the test suite's scrub of the environment.
Importing this module imports no SDK.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass


@dataclass(frozen=True)
class ProviderInfo:
    name: str
    """The prefix of an ``--llm NAME:MODEL`` spec."""
    key_env: str
    """The environment variable holding the API key."""
    base_url_env: str
    """The environment variable the SDK reads for an alternative endpoint."""
    provider_class: str
    """``module:Class`` of the provider (imported only when one is built)."""
    other_env: tuple[str, ...] = ()
    """Further variables the SDK reads (organisation, auth token)."""

    def load(self) -> type:
        module, _, name = self.provider_class.partition(":")
        return getattr(importlib.import_module(module), name)


PROVIDERS: dict[str, ProviderInfo] = {
    "openai": ProviderInfo(
        "openai",
        "OPENAI_API_KEY",
        "OPENAI_BASE_URL",
        "scalar.llm.providers:OpenAIProvider",
        ("OPENAI_ORG_ID", "OPENAI_PROJECT_ID"),
    ),
    "anthropic": ProviderInfo(
        "anthropic",
        "ANTHROPIC_API_KEY",
        "ANTHROPIC_BASE_URL",
        "scalar.llm.providers:AnthropicProvider",
        ("ANTHROPIC_AUTH_TOKEN",),
    ),
}


def provider_env_vars() -> tuple[str, ...]:
    """Every environment variable any provider's SDK reads (tests remove them all)."""
    return tuple(v for p in PROVIDERS.values() for v in (p.key_env, p.base_url_env, *p.other_env))


def missing_key(name: str, base_url: str | None = None) -> str | None:
    """Why a provider cannot be built from this environment, or None when it can.

    A base URL (the flag or the provider's variable) points at a server that may want no
    key (vLLM, Ollama, llama.cpp), so it excuses a missing one.
    """
    info = PROVIDERS[name]
    if os.environ.get(info.key_env) or base_url or os.environ.get(info.base_url_env):
        return None
    return f"{info.key_env} is not set (or pass --llm-base-url for a local server)"
