"""Providers over the real SDKs against the local server: requests, parsing, error mapping."""

from __future__ import annotations

import email.utils
import time

import pytest

from scalar.llm import (
    AnthropicProvider,
    Message,
    OpenAIProvider,
    ProviderError,
    Request,
    TransientError,
    default_llm_spec,
    parse_llm_spec,
)
from scalar.llm.providers import parse_retry_after, scrub, to_anthropic_messages

KEY = "sk-test-SECRET123"
SCHEMA = {"type": "object", "properties": {"name": {"type": "string"}}}


def request(*messages: Message, schema=None, **kwargs) -> Request:
    return Request(messages=tuple(messages), json_schema=schema, **kwargs)


def openai(server, timeout_s: float = 5.0) -> OpenAIProvider:
    return OpenAIProvider("gpt-test", base_url=server.base_url, api_key=KEY, timeout_s=timeout_s)


def anthropic(server, timeout_s: float = 5.0) -> AnthropicProvider:
    return AnthropicProvider(
        "claude-test", api_key=KEY, base_url=server.root_url, timeout_s=timeout_s
    )


@pytest.mark.parametrize(
    ("spec", "parsed"),
    [
        ("none", ("none", None)),
        (" None ", ("none", None)),
        ("openai:gpt-4o", ("openai", "gpt-4o")),
        ("anthropic:claude-sonnet-4-5", ("anthropic", "claude-sonnet-4-5")),
        ("openai:qwen2.5:7b", ("openai", "qwen2.5:7b")),
    ],
)
def test_parse_llm_spec(spec, parsed):
    assert parse_llm_spec(spec) == parsed


@pytest.mark.parametrize("spec", ["", "gpt-4o", "openai:", "azure:gpt-4o", "openai gpt-4o"])
def test_parse_llm_spec_rejects_with_one_line(spec):
    with pytest.raises(ValueError) as info:
        parse_llm_spec(spec)
    message = str(info.value)
    assert "\n" not in message and "'openai:MODEL'" in message and "'anthropic:MODEL'" in message


def test_default_spec_is_none_even_with_a_key(monkeypatch):
    assert default_llm_spec() == "none"
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    assert default_llm_spec() == "none"


def test_openai_request_shape_and_usage(openai_server):
    openai_server.reply('{"name": "x"}', usage=(40, 9))
    provider = openai(openai_server)
    completion = provider.complete(
        request(Message("user", "propose a skill"), schema=SCHEMA, temperature=0.7, max_tokens=99)
    )
    assert completion.text == '{"name": "x"}' and completion.model == "gpt-test"
    assert (completion.usage.input_tokens, completion.usage.output_tokens) == (40, 9)
    body = openai_server.bodies[0]
    assert body["response_format"] == {"type": "json_object"}
    assert body["temperature"] == 0.7 and body["max_tokens"] == 99
    # JSON mode needs the word "json" somewhere, so an instruction is added.
    assert "json" in body["messages"][0]["content"].lower()
    assert body["messages"][-1] == {"role": "user", "content": "propose a skill"}
    assert KEY not in repr(provider)


def test_openai_extra_goes_in_the_body(openai_server):
    openai_server.reply("ok")
    openai(openai_server).complete(
        request(Message("user", "json please"), schema=SCHEMA, extra={"reasoning_effort": "low"})
    )
    body = openai_server.bodies[0]
    assert body["reasoning_effort"] == "low" and len(body["messages"]) == 1


def test_openai_max_completion_tokens_replaces_max_tokens(openai_server):
    openai_server.reply("ok")
    openai(openai_server).complete(
        request(Message("user", "hi"), extra={"max_completion_tokens": 300})
    )
    body = openai_server.bodies[0]
    assert body["max_completion_tokens"] == 300 and "max_tokens" not in body


def test_openai_base_url_from_environment(openai_server, monkeypatch):
    monkeypatch.setenv("OPENAI_BASE_URL", openai_server.base_url)
    openai_server.reply("from env")
    provider = OpenAIProvider("local-model")
    assert provider.complete(request(Message("user", "hi"))).text == "from env"
    assert openai_server.requests[0]["headers"]["authorization"] == "Bearer not-needed"
    assert provider.secret_values == ()


def test_missing_usage_counts_zero(openai_server):
    openai_server.status(
        200,
        {
            "id": "x",
            "object": "chat.completion",
            "created": 0,
            "model": "gpt-test",
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": "hi"},
                    "finish_reason": "stop",
                }
            ],
        },
    )
    completion = openai(openai_server).complete(request(Message("user", "hi")))
    assert completion.text == "hi" and completion.usage.input_tokens == 0


@pytest.mark.parametrize("make", [openai, anthropic])
@pytest.mark.parametrize(
    ("status", "headers", "retry_after"),
    [
        (429, {"retry-after": "7"}, 7.0),
        (429, {"retry-after-ms": "250"}, 0.25),
        (500, {}, None),
        (503, {}, None),
        (529, {}, None),
        (408, {}, None),
    ],
)
def test_transient_statuses(openai_server, make, status, headers, retry_after):
    openai_server.status(status, headers=headers)
    with pytest.raises(TransientError) as info:
        make(openai_server).complete(request(Message("user", "hi")))
    assert f"HTTP {status}" in str(info.value) and info.value.retry_after_s == retry_after


@pytest.mark.parametrize("make", [openai, anthropic])
@pytest.mark.parametrize("status", [400, 401, 403, 404, 422])
def test_permanent_statuses_are_one_line_without_the_key(openai_server, make, status):
    openai_server.status(status, {"error": {"message": f"nope,\nkey {KEY} rejected"}})
    with pytest.raises(ProviderError) as info:
        make(openai_server).complete(request(Message("user", "hi")))
    assert not isinstance(info.value, TransientError)
    message = str(info.value)
    assert f"HTTP {status}" in message and "\n" not in message
    assert KEY not in message and "rejected" in message


@pytest.mark.parametrize("make", [openai, anthropic])
@pytest.mark.parametrize("body", [b"{not json", b"", b"<html>502 Bad Gateway</html>"])
def test_malformed_bodies_are_transient(openai_server, make, body):
    openai_server.malformed(body)
    with pytest.raises(TransientError, match="malformed"):
        make(openai_server).complete(request(Message("user", "hi")))


@pytest.mark.parametrize("make", [openai, anthropic])
def test_stall_is_a_timeout(openai_server, make):
    openai_server.stall(5.0)
    started = time.monotonic()
    with pytest.raises(TransientError, match="timed out"):
        make(openai_server, timeout_s=0.3).complete(request(Message("user", "hi")))
    assert time.monotonic() - started < 3.0


def test_connection_refused_is_transient(openai_server):
    provider = openai(openai_server)
    openai_server.close()
    with pytest.raises(TransientError, match="connection failed"):
        provider.complete(request(Message("user", "hi")))


def test_anthropic_conversion_and_parsing(openai_server):
    openai_server.reply('{"name": "x"}', usage=(30, 4))
    provider = anthropic(openai_server)
    completion = provider.complete(
        request(
            Message("system", "You are a planner."),
            Message("user", "Reply in JSON."),
            Message("system", "Be brief."),
            Message("user", "Now."),
            schema=SCHEMA,
            temperature=0.2,
            max_tokens=50,
        )
    )
    assert completion.text == '{"name": "x"}' and completion.usage.output_tokens == 4
    (sent,) = openai_server.requests
    assert sent["path"] == "/v1/messages"
    body = sent["body"]
    assert body["system"] == "You are a planner.\n\nBe brief."
    assert body["messages"] == [{"role": "user", "content": "Reply in JSON.\n\nNow."}]
    assert (
        body["max_tokens"] == 50 and body["temperature"] == 0.2 and body["model"] == "claude-test"
    )


def test_anthropic_without_temperature(openai_server):
    openai_server.reply("ok")
    provider = AnthropicProvider(
        "claude-test", api_key=KEY, base_url=openai_server.root_url, send_temperature=False
    )
    provider.complete(request(Message("user", "hi")))
    assert "temperature" not in openai_server.bodies[0] and "system" not in openai_server.bodies[0]


def test_to_anthropic_messages_merges_turns():
    system, turns = to_anthropic_messages(
        [
            Message("user", "a"),
            Message("user", "b"),
            Message("assistant", "c"),
            Message("user", "d"),
        ]
    )
    assert system is None
    assert turns == [
        {"role": "user", "content": "a\n\nb"},
        {"role": "assistant", "content": "c"},
        {"role": "user", "content": "d"},
    ]


def test_anthropic_key_required_without_base_url():
    with pytest.raises(ValueError, match="ANTHROPIC_API_KEY is not set"):
        AnthropicProvider("claude-test")


def test_parse_retry_after():
    assert parse_retry_after(None) is None
    assert parse_retry_after({"retry-after": "2.5"}) == 2.5
    assert parse_retry_after({"retry-after": "soon"}) is None
    assert parse_retry_after({"retry-after": "-4"}) == 0.0
    future = email.utils.formatdate(time.time() + 30, usegmt=True)
    assert 25 <= parse_retry_after({"retry-after": future}) <= 31


def test_scrub():
    text = f"key {KEY}; other sk-proj-abcdefghijklmnop12; task-manager; sk-short"
    cleaned = scrub(text, [KEY])
    assert KEY not in cleaned and "sk-proj-abcdefghijklmnop12" not in cleaned
    assert "task-manager" in cleaned and "sk-short" in cleaned
