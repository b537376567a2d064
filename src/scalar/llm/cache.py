"""A persistent response cache: identical requests replay instead of calling the model.

The key hashes everything that determines a response (provider, model, sampling
parameters, schema, extra parameters, messages), so a rerun with the same prompts costs
nothing and ``--llm-offline`` can replay a whole run. One SQLite file in WAL mode: two
processes may read and write it at once. It stores keys and responses only, never a
credential.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from contextlib import closing, suppress
from pathlib import Path

from scalar.llm.base import Completion, LLMError, Request, Usage

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    text TEXT NOT NULL,
    input_tokens INTEGER NOT NULL,
    output_tokens INTEGER NOT NULL,
    model TEXT NOT NULL,
    created REAL NOT NULL
)
"""


def request_key(provider: str, model: str, request: Request) -> str:
    """sha256 of a canonical JSON of everything that determines the response."""
    payload = {
        "provider": provider,
        "model": model,
        "temperature": request.temperature,
        "max_tokens": request.max_tokens,
        "json_schema": request.json_schema,
        "extra": request.extra,
        "messages": [m.to_dict() for m in request.messages],
    }
    canonical = json.dumps(
        payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str
    )
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


class CacheError(LLMError):
    """The cache file exists but is not a cache this code can read."""


class ResponseCache:
    """``get``/``put`` completions by key in one SQLite file (parent dirs are created)."""

    def __init__(self, path: str | Path, timeout_s: float = 30.0) -> None:
        self.path = Path(path)
        self._timeout_s = timeout_s
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with closing(self._connect()) as conn, conn:
                # WAL lets readers and a writer overlap; where the filesystem refuses it
                # (no shared memory), the default rollback journal is still safe.
                with suppress(sqlite3.OperationalError):
                    conn.execute("PRAGMA journal_mode=WAL")
                conn.execute(_SCHEMA)
                conn.execute("SELECT key, text, input_tokens, output_tokens, model FROM responses")
        except (sqlite3.DatabaseError, OSError) as err:
            raise CacheError(
                f"LLM cache {self.path} is unusable ({err}); move it aside or name another "
                "with --llm-cache"
            ) from None

    def _connect(self) -> sqlite3.Connection:
        """A fresh connection per operation: safe across threads and processes."""
        return sqlite3.connect(self.path, timeout=self._timeout_s)

    def get(self, key: str) -> Completion | None:
        """The stored completion (``cached=True``, zero latency), or None."""
        with closing(self._connect()) as conn:
            row = conn.execute(
                "SELECT text, input_tokens, output_tokens, model FROM responses WHERE key = ?",
                (key,),
            ).fetchone()
        if row is None:
            return None
        text, input_tokens, output_tokens, model = row
        return Completion(
            text=text,
            usage=Usage(int(input_tokens), int(output_tokens)),
            model=model,
            latency_s=0.0,
            cached=True,
        )

    def put(self, key: str, completion: Completion) -> None:
        """Store (or replace) the completion for ``key``."""
        with closing(self._connect()) as conn, conn:
            conn.execute(
                "INSERT OR REPLACE INTO responses VALUES (?, ?, ?, ?, ?, ?)",
                (
                    key,
                    completion.text,
                    completion.usage.input_tokens,
                    completion.usage.output_tokens,
                    completion.model,
                    time.time(),
                ),
            )

    def __len__(self) -> int:
        with closing(self._connect()) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and self.get(key) is not None
