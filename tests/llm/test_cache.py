"""ResponseCache: stable keys, round trips, sharing one file between instances."""

from __future__ import annotations

import sqlite3
import threading
from dataclasses import replace

import pytest

from scalar.llm import Completion, Message, Request, ResponseCache, Usage, request_key

REQUEST = Request(messages=(Message("system", "s"), Message("user", "u")))


def test_key_is_stable_and_covers_every_field():
    key = request_key("openai", "gpt-4o", REQUEST)
    assert key == request_key("openai", "gpt-4o", Request(messages=REQUEST.messages))
    assert len(key) == 64
    variants = [
        request_key("anthropic", "gpt-4o", REQUEST),
        request_key("openai", "gpt-4o-mini", REQUEST),
        request_key("openai", "gpt-4o", replace(REQUEST, temperature=0.5)),
        request_key("openai", "gpt-4o", replace(REQUEST, max_tokens=10)),
        request_key("openai", "gpt-4o", replace(REQUEST, json_schema={"type": "object"})),
        request_key("openai", "gpt-4o", replace(REQUEST, extra={"seed": 1})),
        request_key("openai", "gpt-4o", replace(REQUEST, messages=REQUEST.messages[:1])),
    ]
    assert len({key, *variants}) == len(variants) + 1


def test_key_ignores_dict_order():
    a = replace(REQUEST, json_schema={"a": 1, "b": 2}, extra={"x": 1, "y": 2})
    b = replace(REQUEST, json_schema={"b": 2, "a": 1}, extra={"y": 2, "x": 1})
    assert request_key("openai", "m", a) == request_key("openai", "m", b)


def test_round_trip_and_shared_file(tmp_path):
    path = tmp_path / "deep" / "dir" / "llm.sqlite"
    writer = ResponseCache(path)
    reader = ResponseCache(path)
    key = request_key("openai", "m", REQUEST)
    assert writer.get(key) is None and key not in writer
    writer.put(key, Completion(text="héllo ✓", usage=Usage(5, 6), model="m-2024", latency_s=1.5))
    hit = reader.get(key)
    assert hit == Completion(text="héllo ✓", usage=Usage(5, 6), model="m-2024", cached=True)
    assert len(reader) == 1 and key in reader
    writer.put(key, Completion(text="replaced", usage=Usage(), model="m"))
    assert reader.get(key).text == "replaced" and len(reader) == 1


def test_file_holds_only_keys_and_responses(tmp_path):
    path = tmp_path / "llm.sqlite"
    ResponseCache(path).put("k", Completion(text="t", usage=Usage(1, 2), model="m"))
    with sqlite3.connect(path) as conn:
        columns = [row[1] for row in conn.execute("PRAGMA table_info(responses)")]
    assert columns == ["key", "text", "input_tokens", "output_tokens", "model", "created"]


def test_concurrent_writers_on_one_file(tmp_path):
    """Two caches on one file (as two processes would have) write at once safely."""
    path = tmp_path / "llm.sqlite"
    caches = [ResponseCache(path), ResponseCache(path)]

    def write(worker: int) -> None:
        cache = caches[worker % 2]
        for i in range(25):
            cache.put(f"{worker}-{i}", Completion(text=str(i), usage=Usage(i, i), model="m"))

    threads = [threading.Thread(target=write, args=(w,)) for w in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(caches[0]) == 100 and caches[1].get("3-24").text == "24"


@pytest.mark.parametrize(
    "content", [b"this is not a database" * 100, b"SQLite format 3\x00" + b"\x00" * 100]
)
def test_a_corrupt_cache_file_is_one_clear_error(tmp_path, content):
    from scalar.llm.cache import CacheError

    path = tmp_path / "llm_cache.sqlite"
    path.write_bytes(content)
    with pytest.raises(CacheError, match="is unusable"):
        ResponseCache(path)
    assert path.read_bytes() == content  # left as it was
