"""The one LLM client every caller uses: cache, budget, retries, JSON repair, call log.

A provider only turns a request into text (:mod:`scalar.llm.base`). Everything a long
experiment needs around that lives here, so the proposer and the analysts stay simple:

* a cache hit costs nothing and makes no call; ``offline=True`` turns a miss into
  :class:`OfflineMiss`, so a recorded run replays exactly;
* a call that could pass the budget is refused before it is made;
* transient failures are retried a bounded number of times with capped, jittered
  exponential backoff (honouring the server's ``retry-after``);
* :meth:`LLMClient.structured` parses the reply into a pydantic model and asks the model
  to repair its own output a bounded number of times; the reply is data, never code;
* every call, hit and failure is one JSON line in the call log, with keys scrubbed.
"""

from __future__ import annotations

import json
import random
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel

from scalar.llm.base import (
    Completion,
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
from scalar.llm.budget import Budget
from scalar.llm.cache import ResponseCache, request_key
from scalar.llm.json_reply import describe_error, extract_json, want_for_schema
from scalar.llm.providers import scrub

__all__ = ["LLMClient", "extract_json", "repair_message"]

ModelT = TypeVar("ModelT", bound=BaseModel)
MessageLike = Message | Mapping[str, str]

MAX_ECHO_CHARS = 8000
"""A reply quoted back in a repair turn is cut to this length (garbage can be huge)."""


def _as_message(message: MessageLike) -> Message:
    if isinstance(message, Message):
        return message
    return Message(role=message["role"], content=message["content"])  # type: ignore[arg-type]


def _echo(text: str) -> str:
    if len(text) <= MAX_ECHO_CHARS:
        return text
    return text[:MAX_ECHO_CHARS] + f"\n[... {len(text) - MAX_ECHO_CHARS} more characters cut]"


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def repair_message(error: str) -> str:
    """The user turn that asks the model to fix its previous reply."""
    return (
        "Your previous reply could not be used: "
        f"{error}\n"
        "Reply again with the corrected JSON only: no prose, no code, no comments."
    )


class LLMClient:
    """Wraps one provider with cache, budget, bounded retries, repair and logging.

    ``sleep`` and ``rng`` are injectable so tests run without waiting and backoff is
    reproducible. ``temperature`` applies to every request this client makes.
    """

    def __init__(
        self,
        provider: Provider,
        *,
        cache: ResponseCache | None = None,
        log_path: str | Path | None = None,
        budget: Budget | None = None,
        offline: bool = False,
        max_retries: int = 4,
        backoff_base_s: float = 0.5,
        backoff_max_s: float = 20.0,
        temperature: float = 0.0,
        sleep: Callable[[float], None] = time.sleep,
        rng: random.Random | None = None,
    ) -> None:
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        self.provider = provider
        self.cache = cache
        self.log_path = Path(log_path) if log_path is not None else None
        self.budget = budget if budget is not None else Budget(None)
        self.offline = offline
        self.max_retries = max_retries
        self.backoff_base_s = backoff_base_s
        self.backoff_max_s = backoff_max_s
        self.temperature = temperature
        self._sleep = sleep
        self._rng = rng if rng is not None else random.Random(0)
        self._secrets = tuple(getattr(provider, "secret_values", ()) or ())
        self._log_lock = threading.Lock()
        self.network_calls = 0
        """Real provider calls made by this client (every attempt, failed ones too)."""

    # ----------------------------------------------------------------- public calls

    def complete(
        self,
        messages: Sequence[MessageLike],
        *,
        phase: str,
        json_schema: dict[str, Any] | None = None,
        max_tokens: int = 4096,
        extra: Mapping[str, Any] | None = None,
    ) -> Completion:
        """One completion: from the cache if there, else a budgeted, retried call."""
        request = Request(
            messages=tuple(_as_message(m) for m in messages),
            temperature=self.temperature,
            max_tokens=max_tokens,
            json_schema=json_schema,
            extra=dict(extra or {}),
        )
        key = request_key(self.provider.name, self.provider.model, request)
        if self.cache is not None:
            hit = self.cache.get(key)
            if hit is not None:
                self.budget.record(phase, hit.model, hit.usage, cached=True)
                self._log(phase, key, request, attempt=0, completion=hit)
                return hit
        if self.offline:
            self._log(phase, key, request, attempt=0, error="offline: not in the cache")
            raise OfflineMiss(
                f"--llm-offline: no cached response for this {phase!r} request "
                f"(key {key[:12]}); run once online to record it"
            )
        self.budget.check(self.provider.model, request)
        completion = self._call_with_retries(request, phase, key)
        self.budget.record(phase, completion.model, completion.usage)
        if self.cache is not None:
            self.cache.put(key, completion)
        return completion

    def text(self, messages: Sequence[MessageLike], *, phase: str, max_tokens: int = 4096) -> str:
        """The reply's text."""
        return self.complete(messages, phase=phase, max_tokens=max_tokens).text

    def structured(
        self,
        messages: Sequence[MessageLike],
        schema: type[ModelT],
        *,
        phase: str,
        check: Callable[[ModelT], None] | None = None,
        max_repairs: int = 2,
        max_tokens: int = 4096,
    ) -> ModelT:
        """The reply parsed into ``schema`` and passed through ``check``.

        On a parse, validation or ``check`` failure (``check`` raises ValueError), the
        reply and the exact errors go back to the model for a corrected reply, at most
        ``max_repairs`` times; then :class:`OutputInvalid` lists every attempt's error.
        """
        json_schema = schema.model_json_schema()
        want = want_for_schema(json_schema)
        conversation = [_as_message(m) for m in messages]
        errors: list[str] = []
        for attempt in range(max_repairs + 1):
            completion = self.complete(
                conversation, phase=phase, json_schema=json_schema, max_tokens=max_tokens
            )
            try:
                value = schema.model_validate(extract_json(completion.text, want=want))
                if check is not None:
                    check(value)
                return value
            except ValueError as exc:  # pydantic's ValidationError is a ValueError
                error = describe_error(exc)
            errors.append(error)
            self._log_invalid(phase, schema.__name__, attempt, error)
            conversation += [
                Message("assistant", _echo(completion.text)),
                Message("user", repair_message(error)),
            ]
        listed = "; ".join(f"attempt {i + 1}: {_clip(e, 300)}" for i, e in enumerate(errors))
        raise OutputInvalid(
            f"{schema.__name__}: the model's output was invalid after {max_repairs} "
            f"repair(s): {listed}",
            attempts=errors,
        )

    @property
    def usage(self) -> dict[str, Any]:
        """``{"phases": {phase: {calls, cached, input_tokens, output_tokens, cost_usd}},
        "network_calls": int, "cost_usd": float}`` (JSON-ready)."""
        return {
            "phases": self.budget.summary(),
            "network_calls": self.network_calls,
            "cost_usd": self.budget.spent_usd,
        }

    # ----------------------------------------------------------------- retries

    def backoff_s(self, retry: int, retry_after_s: float | None = None) -> float:
        """Seconds before retry number ``retry`` (0-based): the server's ``retry-after``
        when given, else full jitter over ``base * 2**retry``; both capped."""
        if retry_after_s is not None:
            return min(max(retry_after_s, 0.0), self.backoff_max_s)
        ceiling = min(self.backoff_max_s, self.backoff_base_s * (2.0**retry))
        return self._rng.uniform(0.0, ceiling)

    def _call_with_retries(self, request: Request, phase: str, key: str) -> Completion:
        """Up to ``max_retries + 1`` attempts; only :class:`TransientError` is retried."""
        last_error: TransientError | None = None
        for attempt in range(1, self.max_retries + 2):
            self.network_calls += 1
            started = time.monotonic()
            try:
                completion = self.provider.complete(request)
            except TransientError as exc:
                latency = time.monotonic() - started
                self._log(phase, key, request, attempt=attempt, error=str(exc), latency=latency)
                last_error = exc
                if attempt <= self.max_retries:
                    self._sleep(self.backoff_s(attempt - 1, exc.retry_after_s))
                continue
            except ProviderError as exc:
                latency = time.monotonic() - started
                self._log(phase, key, request, attempt=attempt, error=str(exc), latency=latency)
                raise
            self._log(phase, key, request, attempt=attempt, completion=completion)
            return completion
        raise RetriesExhausted(
            f"{self.provider.name}:{self.provider.model}: gave up after "
            f"{self.max_retries + 1} attempts; last error: {last_error}"
        )

    # ----------------------------------------------------------------- call log

    def _log(
        self,
        phase: str,
        key: str,
        request: Request,
        *,
        attempt: int,
        completion: Completion | None = None,
        error: str | None = None,
        latency: float | None = None,
    ) -> None:
        """One JSON line per call, cache hit or failed attempt."""
        if self.log_path is None:
            return
        usage = completion.usage if completion is not None else Usage()
        record = {
            "time": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "event": "call" if error is None else "error",
            "phase": phase,
            "provider": self.provider.name,
            "model": completion.model if completion is not None else self.provider.model,
            "key": key,
            "cached": bool(completion is not None and completion.cached),
            "attempt": attempt,
            "messages": [m.to_dict() for m in request.messages],
            "response": completion.text if completion is not None else None,
            "error": error,
            "usage": {"input_tokens": usage.input_tokens, "output_tokens": usage.output_tokens},
            "latency_s": completion.latency_s if completion is not None else latency,
        }
        self._write(record)

    def _log_invalid(self, phase: str, schema: str, attempt: int, error: str) -> None:
        """A structured reply that failed validation (the call itself is logged already)."""
        if self.log_path is None:
            return
        self._write(
            {
                "time": datetime.now(UTC).isoformat(timespec="milliseconds"),
                "event": "invalid",
                "phase": phase,
                "provider": self.provider.name,
                "model": self.provider.model,
                "schema": schema,
                "repair": attempt,
                "error": error,
            }
        )

    def _write(self, record: dict[str, Any]) -> None:
        assert self.log_path is not None
        # A secret is matched both raw and as it appears inside a JSON string.
        secrets = self._secrets + tuple(json.dumps(s)[1:-1] for s in self._secrets)
        line = scrub(json.dumps(record, ensure_ascii=False, default=str), secrets)
        with self._log_lock:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            with self.log_path.open("a", encoding="utf-8") as handle:
                handle.write(line + "\n")
