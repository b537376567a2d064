"""The two real providers (OpenAI-compatible chat completions, Anthropic messages).

Each one turns a :class:`Request` into a :class:`Completion` with one SDK call and maps
the SDK's exceptions onto :class:`TransientError` (a retry may help) or
:class:`ProviderError` (it will not). Retries, caching and budgets are the client's job,
so the SDKs' own retries are off. The SDKs are imported inside the constructors, which
keeps ``import scalar.llm`` cheap and lets ``--llm none`` runs skip them entirely.
"""

from __future__ import annotations

import email.utils
import os
import re
import time
from collections.abc import Mapping, Sequence
from typing import Any

from scalar.llm.base import Completion, Message, ProviderError, Request, TransientError, Usage
from scalar.llm.registry import PROVIDERS

PLACEHOLDER_KEY = "not-needed"
"""Sent as the key to a local server (vLLM, Ollama, llama.cpp) that wants none."""

_KEY_PATTERN = re.compile(r"(?<![A-Za-z0-9])sk-[A-Za-z0-9_\-]{12,}")
_JSON_ONLY = "Reply with a single JSON value only, with no prose around it."


def parse_llm_spec(spec: str) -> tuple[str, str | None]:
    """``"none"`` -> ``("none", None)``; ``"openai:gpt-4o"`` -> ``("openai", "gpt-4o")``.

    Only the first colon splits, so local model tags such as ``openai:llama3.1:8b`` work.
    """
    text = spec.strip()
    if text.lower() == "none":
        return "none", None
    name, sep, model = text.partition(":")
    if sep and name.lower() in PROVIDERS and model.strip():
        return name.lower(), model.strip()
    raise ValueError(f"--llm {spec!r}: expected 'none', 'openai:MODEL' or 'anthropic:MODEL'")


def default_llm_spec() -> str:
    """The ``--llm`` default: always ``"none"``.

    Choosing a provider is explicit: an ``OPENAI_API_KEY`` or ``ANTHROPIC_API_KEY`` in the
    environment never turns on paid calls by itself; pass ``--llm openai:MODEL``.
    """
    return "none"


def scrub(text: str, secrets: Sequence[str] = ()) -> str:
    """``text`` with every secret and anything shaped like an ``sk-...`` key redacted."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, "[REDACTED]")
    return _KEY_PATTERN.sub("sk-[REDACTED]", text)


def parse_retry_after(headers: Mapping[str, str] | None) -> float | None:
    """Seconds to wait from ``retry-after-ms`` or ``retry-after`` (seconds or HTTP date)."""
    if not headers:
        return None
    millis = headers.get("retry-after-ms")
    if millis is not None:
        try:
            return max(0.0, float(millis) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _error_detail(exc: Exception) -> str:
    """The server's own error message when the body carries one, else the exception text."""
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        if isinstance(inner, dict) and isinstance(inner.get("message"), str):
            return inner["message"]
        if isinstance(inner, str):
            return inner
    return str(getattr(exc, "message", "") or exc)


def _one_line(text: str, secrets: Sequence[str], limit: int = 300) -> str:
    flat = " ".join(scrub(text, secrets).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def map_sdk_error(exc: Exception, sdk: Any, provider: str, secrets: Sequence[str]) -> ProviderError:
    """Translate an ``openai``/``anthropic`` SDK exception (same class names in both)."""
    if isinstance(exc, sdk.APITimeoutError):
        return TransientError(f"{provider}: request timed out")
    if isinstance(exc, sdk.APIConnectionError):
        return TransientError(f"{provider}: connection failed ({type(exc).__name__})")
    if isinstance(exc, sdk.APIResponseValidationError):
        return TransientError(f"{provider}: malformed response from the server")
    if isinstance(exc, sdk.APIStatusError):
        status = int(exc.status_code)
        message = f"{provider} HTTP {status}: {_one_line(_error_detail(exc), secrets)}"
        if status in (408, 409, 429) or status >= 500:
            headers = getattr(getattr(exc, "response", None), "headers", None)
            return TransientError(message, retry_after_s=parse_retry_after(headers))
        return ProviderError(message)
    return ProviderError(f"{provider}: {type(exc).__name__}: {_one_line(str(exc), secrets)}")


def _with_json_instruction(messages: Sequence[Message]) -> list[Message]:
    """Add a JSON-only instruction unless a message already asks for JSON.

    OpenAI's ``json_object`` mode refuses requests whose messages never say "json".
    """
    if any("json" in m.content.lower() for m in messages):
        return list(messages)
    return [Message("system", _JSON_ONLY), *messages]


def _resolve_key(api_key: str | None, provider: str, base_url: str | None) -> str:
    key = api_key or os.environ.get(PROVIDERS[provider].key_env)
    if key:
        return key
    if base_url is None:
        raise ValueError(
            f"{PROVIDERS[provider].key_env} is not set (or pass --llm-base-url for a local server)"
        )
    return PLACEHOLDER_KEY


class OpenAIProvider:
    """OpenAI chat completions, or any server speaking the same protocol (``base_url``).

    ``Request.extra`` is merged into the request body; an ``extra`` with
    ``max_completion_tokens`` (OpenAI's reasoning models) replaces ``max_tokens``.
    """

    name = "openai"

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout_s: float = 60.0,
    ) -> None:
        import openai

        self.model = model
        self.base_url = base_url or os.environ.get(PROVIDERS["openai"].base_url_env) or None
        key = _resolve_key(api_key, "openai", self.base_url)
        self._secrets = () if key == PLACEHOLDER_KEY else (key,)
        self._sdk = openai
        options: dict[str, Any] = {"api_key": key, "timeout": timeout_s, "max_retries": 0}
        if self.base_url is not None:
            options["base_url"] = self.base_url
        self._client = openai.OpenAI(**options)

    @property
    def secret_values(self) -> tuple[str, ...]:
        """Strings the client must never log (the API key)."""
        return self._secrets

    def __repr__(self) -> str:
        return f"OpenAIProvider(model={self.model!r}, base_url={self.base_url!r})"

    def complete(self, request: Request) -> Completion:
        """One chat-completions call; JSON mode when the request carries a schema."""
        messages = list(request.messages)
        kwargs: dict[str, Any] = {
            "model": self.model,
            "temperature": request.temperature,
            "max_tokens": request.max_tokens,
        }
        if request.json_schema is not None:
            messages = _with_json_instruction(messages)
            kwargs["response_format"] = {"type": "json_object"}
        if request.extra:
            kwargs["extra_body"] = dict(request.extra)
            if "max_completion_tokens" in request.extra:  # reasoning models refuse max_tokens
                del kwargs["max_tokens"]
        started = time.monotonic()
        try:
            response = self._client.chat.completions.create(
                messages=[m.to_dict() for m in messages], **kwargs
            )
        except self._sdk.OpenAIError as exc:
            raise map_sdk_error(exc, self._sdk, self.name, self._secrets) from None
        except ValueError:  # the SDK could not decode the body (json.JSONDecodeError)
            raise TransientError(f"{self.name}: malformed response body") from None
        latency = time.monotonic() - started
        return _openai_completion(response, self.model, latency)


def _openai_completion(response: Any, model: str, latency_s: float) -> Completion:
    """Read text, usage and model from a chat.completion, tolerating missing parts."""
    try:
        choice = response.choices[0]
        text = choice.message.content or ""
    except (AttributeError, IndexError, TypeError):
        raise TransientError("openai: malformed response (no choices)") from None
    usage = getattr(response, "usage", None)
    return Completion(
        text=text,
        usage=Usage(
            int(getattr(usage, "prompt_tokens", 0) or 0),
            int(getattr(usage, "completion_tokens", 0) or 0),
        ),
        model=str(getattr(response, "model", None) or model),
        latency_s=latency_s,
    )


def to_anthropic_messages(
    messages: Sequence[Message],
) -> tuple[str | None, list[dict[str, str]]]:
    """Split off system messages (joined) and merge consecutive same-role turns."""
    system = [m.content for m in messages if m.role == "system"]
    turns: list[dict[str, str]] = []
    for message in messages:
        if message.role == "system":
            continue
        if turns and turns[-1]["role"] == message.role:
            turns[-1]["content"] += "\n\n" + message.content
        else:
            turns.append({"role": message.role, "content": message.content})
    return ("\n\n".join(system) if system else None), turns


class AnthropicProvider:
    """Anthropic's messages API; system messages travel in ``system=``.

    The installed SDK has no ``temperature`` argument, so it is sent in the request body
    (``send_temperature=False`` leaves it out for models that reject it).
    """

    name = "anthropic"

    def __init__(
        self,
        model: str,
        api_key: str | None = None,
        base_url: str | None = None,
        timeout_s: float = 60.0,
        send_temperature: bool = True,
    ) -> None:
        import anthropic

        self.model = model
        self.base_url = base_url or os.environ.get(PROVIDERS["anthropic"].base_url_env) or None
        key = _resolve_key(api_key, "anthropic", self.base_url)
        self._secrets = () if key == PLACEHOLDER_KEY else (key,)
        self._sdk = anthropic
        self.send_temperature = send_temperature
        self._client = anthropic.Anthropic(
            api_key=key, base_url=self.base_url, timeout=timeout_s, max_retries=0
        )

    @property
    def secret_values(self) -> tuple[str, ...]:
        """Strings the client must never log (the API key)."""
        return self._secrets

    def __repr__(self) -> str:
        return f"AnthropicProvider(model={self.model!r}, base_url={self.base_url!r})"

    def complete(self, request: Request) -> Completion:
        """One messages call; a JSON-only instruction when the request carries a schema."""
        messages = list(request.messages)
        if request.json_schema is not None:
            messages = _with_json_instruction(messages)
        system, turns = to_anthropic_messages(messages)
        kwargs: dict[str, Any] = {"model": self.model, "max_tokens": request.max_tokens}
        if system is not None:
            kwargs["system"] = system
        body = dict(request.extra)
        if self.send_temperature:
            body.setdefault("temperature", request.temperature)
        if body:
            kwargs["extra_body"] = body
        started = time.monotonic()
        try:
            response = self._client.messages.create(messages=turns, **kwargs)
        except self._sdk.AnthropicError as exc:
            raise map_sdk_error(exc, self._sdk, self.name, self._secrets) from None
        except ValueError:  # the SDK could not decode the body (json.JSONDecodeError)
            raise TransientError(f"{self.name}: malformed response body") from None
        latency = time.monotonic() - started
        return _anthropic_completion(response, self.model, latency)


def _anthropic_completion(response: Any, model: str, latency_s: float) -> Completion:
    """Join the text blocks of a Message and read its usage."""
    blocks = getattr(response, "content", None)
    if not isinstance(blocks, list):
        raise TransientError("anthropic: malformed response (no content)")
    text = "".join(
        getattr(block, "text", "") or "" for block in blocks if getattr(block, "type", "") == "text"
    )
    usage = getattr(response, "usage", None)
    return Completion(
        text=text,
        usage=Usage(
            int(getattr(usage, "input_tokens", 0) or 0),
            int(getattr(usage, "output_tokens", 0) or 0),
        ),
        model=str(getattr(response, "model", None) or model),
        latency_s=latency_s,
    )


def make_provider(
    name: str,
    model: str,
    *,
    base_url: str | None = None,
    api_key: str | None = None,
    timeout_s: float = 60.0,
) -> OpenAIProvider | AnthropicProvider:
    """Build the provider named in an ``--llm`` spec."""
    if name not in PROVIDERS:
        raise ValueError(f"unknown LLM provider {name!r}: expected one of {', '.join(PROVIDERS)}")
    provider_class = PROVIDERS[name].load()
    return provider_class(model, base_url=base_url, api_key=api_key, timeout_s=timeout_s)
