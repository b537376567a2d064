"""LLMClient driving the real openai SDK against the scripted local server.

Covers the behaviours a long unattended run depends on: JSON repair, unsafe output
rejected as data, bounded retries with capped backoff, timeouts, budget refusal before
any request, cache replay (online and ``offline=True``), and a call log without keys.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict, Field
from server import ScriptedOpenAIServer

from scalar.llm import (
    Budget,
    BudgetExceeded,
    LLMClient,
    OfflineMiss,
    OpenAIProvider,
    OutputInvalid,
    ProviderError,
    ResponseCache,
    RetriesExhausted,
    make_client,
)

KEY = "sk-test-SECRET123"
USER = [
    {"role": "system", "content": "You propose skills as JSON."},
    {"role": "user", "content": "go"},
]


class SkillSketch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[a-z_]+$")
    count: int = Field(ge=1)


SAFE_EXPRESSION = r"^[a-z_][a-z0-9_]*(\s*[-+*]\s*([a-z_][a-z0-9_]*|[0-9]+))*$"


class RewardSpec(BaseModel):
    """A reward is a whitelisted arithmetic expression over factor names: data, not code."""

    model_config = ConfigDict(extra="forbid")
    reward: str = Field(pattern=SAFE_EXPRESSION, max_length=200)


def make(server: ScriptedOpenAIServer, tmp_path: Path, *, timeout_s: float = 5.0, **kwargs):
    """A client over the real openai SDK, with sleeps recorded instead of taken."""
    sleeps: list[float] = []
    provider = OpenAIProvider(
        "test-model", base_url=server.base_url, api_key=KEY, timeout_s=timeout_s
    )
    kwargs.setdefault("log_path", tmp_path / "run" / "llm_calls.jsonl")
    client = LLMClient(provider, sleep=sleeps.append, **kwargs)
    return client, sleeps


def log_lines(tmp_path: Path) -> list[dict]:
    path = tmp_path / "run" / "llm_calls.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_normal_reply_reaches_server_and_is_accounted(openai_server, tmp_path, network_guard):
    openai_server.reply("hello there", usage=(12, 3))
    client, sleeps = make(openai_server, tmp_path)
    completion = client.complete(USER, phase="propose", max_tokens=64)
    assert completion.text == "hello there" and not completion.cached
    body = openai_server.bodies[0]
    assert body["model"] == "test-model" and body["max_tokens"] == 64
    assert body["temperature"] == 0.0 and "response_format" not in body
    assert body["messages"] == USER
    assert openai_server.requests[0]["headers"]["authorization"] == f"Bearer {KEY}"
    assert client.usage["phases"]["propose"] == {
        "calls": 1,
        "cached": 0,
        "input_tokens": 12,
        "output_tokens": 3,
        "cost_usd": 0.0,
    }
    assert client.network_calls == 1 and sleeps == []
    (line,) = log_lines(tmp_path)
    assert line["phase"] == "propose" and line["response"] == "hello there"
    assert line["attempt"] == 1 and line["cached"] is False
    network_guard.assert_loopback_only()
    assert network_guard.connected and set(network_guard.connected) == {"127.0.0.1"}


def test_malformed_json_is_repaired(openai_server, tmp_path):
    openai_server.reply('Sure! ```json\n{"name": "collect_wood", "count": \n```')
    openai_server.reply('```json\n{"name": "collect_wood", "count": 3}\n```')
    client, _ = make(openai_server, tmp_path)
    sketch = client.structured(USER, SkillSketch, phase="propose")
    assert sketch == SkillSketch(name="collect_wood", count=3)
    first, second = openai_server.bodies
    assert first["response_format"] == {"type": "json_object"}
    repair = second["messages"]
    assert repair[:2] == USER and repair[2]["role"] == "assistant"
    assert repair[3]["role"] == "user" and "no valid JSON object" in repair[3]["content"]
    assert "corrected JSON only" in repair[3]["content"]
    events = [line.get("event") for line in log_lines(tmp_path)]
    assert events == ["call", "invalid", "call"]


def test_wrong_keys_are_repaired_with_exact_errors(openai_server, tmp_path):
    openai_server.reply('{"nme": "collect_wood", "cnt": 3}')
    openai_server.reply('{"name": "collect_wood", "count": 3}')
    client, _ = make(openai_server, tmp_path)
    assert client.structured(USER, SkillSketch, phase="propose").count == 3
    message = openai_server.bodies[1]["messages"][-1]["content"]
    assert "name: Field required" in message and "count: Field required" in message
    assert "nme: Extra inputs are not permitted" in message


def test_semantic_check_failure_is_repaired(openai_server, tmp_path):
    openai_server.reply('{"name": "collect_wood", "count": 99}')
    openai_server.reply('{"name": "collect_wood", "count": 2}')
    client, _ = make(openai_server, tmp_path)

    def check(sketch: SkillSketch) -> None:
        if sketch.count > 10:
            raise ValueError(f"count {sketch.count} is more than the inventory can hold (10)")

    assert client.structured(USER, SkillSketch, phase="propose", check=check).count == 2
    assert "more than the inventory can hold" in openai_server.bodies[1]["messages"][-1]["content"]


def test_unsafe_code_is_rejected_as_data_and_never_run(openai_server, tmp_path):
    marker = tmp_path / "PWNED"
    unsafe = json.dumps({"reward": f"__import__('os').system('touch {marker}')"})
    openai_server.reply(unsafe)
    openai_server.reply('{"reward": "wood + 2 * stone"}')
    client, _ = make(openai_server, tmp_path)
    assert client.structured(USER, RewardSpec, phase="propose").reward == "wood + 2 * stone"
    assert (
        "reward: String should match pattern" in openai_server.bodies[1]["messages"][-1]["content"]
    )

    for _ in range(3):
        openai_server.reply(unsafe)
    with pytest.raises(OutputInvalid) as info:
        client.structured(USER, RewardSpec, phase="propose", max_repairs=2)
    assert len(info.value.attempts) == 3 and "attempt 3: reward:" in str(info.value)
    assert all("String should match pattern" in error for error in info.value.attempts)
    assert not marker.exists()


def test_429_is_retried_honouring_retry_after(openai_server, tmp_path):
    openai_server.status(429, headers={"retry-after": "3"})
    openai_server.status(429, headers={"retry-after": "999"})
    openai_server.status(429)
    openai_server.reply("finally")
    client, sleeps = make(openai_server, tmp_path, backoff_base_s=0.5, backoff_max_s=20.0)
    assert client.text(USER, phase="propose") == "finally"
    assert len(openai_server.requests) == 4 and client.network_calls == 4
    assert sleeps[:2] == [3.0, 20.0]  # the server's value, then capped
    assert 0.0 <= sleeps[2] <= 0.5 * 2**2  # full jitter on the third retry
    attempts = [(line["attempt"], line["error"] is None) for line in log_lines(tmp_path)]
    assert attempts == [(1, False), (2, False), (3, False), (4, True)]


@pytest.mark.parametrize("statuses", [(500, 503, 500, 503), (503, 503, 503, 503)])
def test_5xx_exhausts_after_max_retries_plus_one(openai_server, tmp_path, statuses):
    for status in statuses:
        openai_server.status(status)
    client, sleeps = make(openai_server, tmp_path, max_retries=3, backoff_base_s=1.0)
    with pytest.raises(
        RetriesExhausted, match=f"4 attempts; last error: openai HTTP {statuses[-1]}"
    ):
        client.complete(USER, phase="propose")
    assert len(openai_server.requests) == 4 and client.network_calls == 4
    assert len(sleeps) == 3
    assert all(0.0 <= s <= min(20.0, 1.0 * 2**i) for i, s in enumerate(sleeps))


def test_stall_times_out_and_is_retried(openai_server, tmp_path):
    openai_server.stall(5.0)
    openai_server.reply("after the stall")
    client, sleeps = make(openai_server, tmp_path, timeout_s=0.5)
    assert client.text(USER, phase="propose") == "after the stall"
    assert len(openai_server.requests) == 2 and len(sleeps) == 1
    assert "timed out" in log_lines(tmp_path)[0]["error"]


def test_client_errors_are_not_retried_and_hide_the_key(openai_server, tmp_path):
    openai_server.status(401, {"error": {"message": f"Incorrect API key provided: {KEY}"}})
    client, sleeps = make(openai_server, tmp_path)
    with pytest.raises(ProviderError) as info:
        client.complete(USER, phase="propose")
    assert not isinstance(info.value, RetriesExhausted)
    assert "HTTP 401" in str(info.value) and KEY not in str(info.value)
    assert len(openai_server.requests) == 1 and sleeps == []


def test_budget_refuses_before_any_request(openai_server, tmp_path):
    budget = Budget(0.001, price_in=10.0, price_out=10.0)  # 4096 output tokens: ~$0.04
    client, _ = make(openai_server, tmp_path, budget=budget)
    with pytest.raises(BudgetExceeded, match="--llm-budget-usd"):
        client.complete(USER, phase="propose")
    assert openai_server.requests == [] and client.network_calls == 0


def test_budget_counts_what_was_spent(openai_server, tmp_path):
    budget = Budget(0.2, price_in=1000.0, price_out=1000.0)  # $0.001 per token
    openai_server.reply("spent", usage=(100, 50))
    client, _ = make(openai_server, tmp_path, budget=budget)
    client.complete(USER, phase="propose", max_tokens=100)  # estimate ~$0.11: fits
    assert budget.spent_usd == pytest.approx(0.15)
    with pytest.raises(BudgetExceeded):
        client.complete(
            USER + [{"role": "user", "content": "more"}], phase="analyze", max_tokens=100
        )
    assert len(openai_server.requests) == 1
    assert client.usage["cost_usd"] == pytest.approx(0.15)


def test_cache_hit_then_offline_replay(openai_server, tmp_path, network_guard):
    cache_path = tmp_path / "cache" / "llm.sqlite"
    openai_server.reply('{"name": "collect_wood", "count": 3}')
    client, _ = make(openai_server, tmp_path, cache=ResponseCache(cache_path))
    first = client.structured(USER, SkillSketch, phase="propose")
    again = client.structured(USER, SkillSketch, phase="propose")
    assert first == again and len(openai_server.requests) == 1 and client.network_calls == 1
    assert client.usage["phases"]["propose"]["cached"] == 1
    assert [line["cached"] for line in log_lines(tmp_path)] == [False, True]

    connections = len(network_guard.connected)
    replay = make_client("openai:test-model", cache_path=cache_path, offline=True)
    assert replay is not None
    assert replay.structured(USER, SkillSketch, phase="propose") == first
    assert replay.network_calls == 0 and len(openai_server.requests) == 1
    with pytest.raises(OfflineMiss, match="no cached response"):
        replay.complete([{"role": "user", "content": "never asked"}], phase="propose")
    assert len(network_guard.connected) == connections


def test_repaired_exchange_replays_offline(openai_server, tmp_path):
    cache_path = tmp_path / "llm.sqlite"
    openai_server.reply("not json at all")
    openai_server.reply('{"name": "place_table", "count": 1}')
    client, _ = make(openai_server, tmp_path, cache=ResponseCache(cache_path))
    online = client.structured(USER, SkillSketch, phase="propose")
    offline = LLMClient(client.provider, cache=ResponseCache(cache_path), offline=True)
    assert offline.structured(USER, SkillSketch, phase="propose") == online
    assert offline.network_calls == 0 and len(openai_server.requests) == 2


def test_logs_and_cache_never_hold_the_key(openai_server, tmp_path):
    cache_path = tmp_path / "llm.sqlite"
    openai_server.status(401, {"error": {"message": f"bad key {KEY}"}})
    openai_server.status(429, {"error": {"message": f"slow down {KEY}"}}, {"retry-after": "0"})
    openai_server.reply('{"name": "collect_wood", "count": 3}')
    client, _ = make(openai_server, tmp_path, cache=ResponseCache(cache_path))
    with pytest.raises(ProviderError):
        client.complete(USER, phase="propose")
    other_key = "sk-ant-api03-abcdefghijklmnopqrstuv"
    mention = [{"role": "user", "content": f"JSON please; keys {KEY} and {other_key}"}]
    client.structured(mention, SkillSketch, phase="propose")
    client.structured(mention, SkillSketch, phase="propose")  # a cache hit, logged too
    log_text = (tmp_path / "run" / "llm_calls.jsonl").read_text()
    assert len(log_text.splitlines()) == 4
    for secret in (KEY, "SECRET123", other_key):
        assert secret not in log_text
        for path in tmp_path.glob("llm.sqlite*"):
            assert secret.encode() not in path.read_bytes()
    assert "[REDACTED]" in log_text


def test_make_client_none_and_missing_key(openai_server):
    assert make_client("none") is None
    with pytest.raises(ValueError, match="OPENAI_API_KEY is not set .*--llm-base-url"):
        make_client("openai:gpt-4o")
    with pytest.raises(ValueError, match="ANTHROPIC_API_KEY is not set"):
        make_client("anthropic:claude-sonnet-4-5")
    local = make_client("openai:llama3.1:8b", base_url=openai_server.base_url)
    assert local is not None and local.provider.model == "llama3.1:8b"
    openai_server.reply("local")
    assert local.text(USER, phase="propose") == "local"
    assert openai_server.requests[0]["headers"]["authorization"] == "Bearer not-needed"
