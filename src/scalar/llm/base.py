"""The LLM interface: one method for providers, one client for the rest of scalar.

A provider turns messages (plus an optional JSON schema) into text with token usage.
It does nothing else: retries, caching, budgets, JSON repair and logging live in
:class:`scalar.llm.client.LLMClient`, which every caller (proposer, analysts) uses.
Host code only; nothing here is imported by the jitted core.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

Role = Literal["system", "user", "assistant"]


@dataclass(frozen=True)
class Message:
    role: Role
    content: str

    def to_dict(self) -> dict[str, str]:
        return {"role": self.role, "content": self.content}


@dataclass(frozen=True)
class Usage:
    input_tokens: int = 0
    output_tokens: int = 0

    def __add__(self, other: Usage) -> Usage:
        return Usage(
            self.input_tokens + other.input_tokens, self.output_tokens + other.output_tokens
        )


@dataclass(frozen=True)
class Request:
    """Everything that determines a response (and so the cache key)."""

    messages: tuple[Message, ...]
    temperature: float = 0.0
    max_tokens: int = 4096
    json_schema: dict[str, Any] | None = None
    """When set, the provider asks for JSON output (structured output where supported)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Provider parameters that change the output (e.g. reasoning effort)."""


@dataclass(frozen=True)
class Completion:
    text: str
    usage: Usage
    model: str
    latency_s: float = 0.0
    cached: bool = False


class Provider(Protocol):
    """A model behind an API. ``complete`` raises :class:`TransientError` for what a retry
    may fix (timeouts, 429, 5xx, dropped connections) and :class:`ProviderError` otherwise."""

    name: str
    """``openai`` or ``anthropic``: the part before the colon in ``--llm``."""
    model: str

    def complete(self, request: Request) -> Completion: ...


class LLMError(RuntimeError):
    """Base of every error the LLM layer raises on purpose."""


class ProviderError(LLMError):
    """A call failed in a way retrying will not fix (bad key, unknown model, 400)."""


class TransientError(ProviderError):
    """A call failed in a way a retry may fix (timeout, 429, 5xx, connection reset)."""

    def __init__(self, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class RetriesExhausted(ProviderError):
    """Every bounded retry of a transient failure failed."""


class BudgetExceeded(LLMError):
    """The call would take spending past ``--llm-budget-usd``; it was not made."""


class OfflineMiss(LLMError):
    """``--llm-offline``: the response is not in the cache, and no call may be made."""


class OutputInvalid(LLMError):
    """The model's output failed validation after every allowed repair."""

    def __init__(self, message: str, attempts: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.attempts = list(attempts)
        """The validation error of each attempt, first to last."""
