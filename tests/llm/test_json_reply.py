"""extract_json and structured() on garbage: always a clear error, never a crash."""

from __future__ import annotations

import re
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, RootModel

from scalar.llm import LLMClient, OutputInvalid, ScriptedProvider, extract_json
from scalar.llm.json_reply import describe_error, fenced_blocks


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ('{"a": 1}', {"a": 1}),
        ("  [1, 2]\n", [1, 2]),
        ('Here you go:\n```json\n{"a": 1}\n```\nThanks!', {"a": 1}),
        ('```\n{"a": 2}\n```', {"a": 2}),
        ('```python\nx = 1\n```\n```json\n{"a": 3}\n```', {"a": 3}),
        ('I think {"a": {"b": [1, "}"]}} is right', {"a": {"b": [1, "}"]}}),
        ('prose with {braces} then {"a": 4} and {"a": 5}', {"a": 4}),
        ('"just a string"', "just a string"),
    ],
)
def test_extract_json_finds_the_value(text, value):
    assert extract_json(text) == value


def test_want_prefers_the_kind_the_schema_needs():
    text = 'See note [1]. Answer: {"a": 1}'
    assert extract_json(text) == [1]
    assert extract_json(text, want="object") == {"a": 1}
    assert extract_json('{"a": [1]}', want="array") == [1]


@pytest.mark.parametrize(
    "text",
    ["", "   \n", "no json here", "{'a': 1}", '{"a": 1', "```json\n{oops}\n```", "[" * 50_000],
)
def test_extract_json_raises_value_error(text):
    with pytest.raises(ValueError, match="empty|no valid JSON"):
        extract_json(text)


def test_extract_json_rejects_non_text():
    with pytest.raises(ValueError, match="expected the reply as text"):
        extract_json(None)  # type: ignore[arg-type]


def test_huge_garbage_is_bounded_in_time():
    started = time.monotonic()
    backticks = ("`" * 160_000, "```" + "`" * 200_000 + "\n" + "`" * 2, "```\n" * 100_000)
    for garbage in ("{" * 3_000_000, "{[" * 1_000_000 + "x", "a" * 5_000_000, *backticks):
        with pytest.raises(ValueError):
            extract_json(garbage)
    assert time.monotonic() - started < 5.0


class Sketch(BaseModel):
    name: str
    count: int


GARBAGE = [
    "",
    "I cannot help with that.",
    '{"name": 1, "count": "many"}',
    '{"unexpected": true}',
    "[1, 2, 3]",
    "null",
    "x" * 500_000,
    "{" * 100_000,
    '{"name": "a", "count": 1e999999}',
]


@pytest.mark.parametrize("garbage", GARBAGE, ids=range(len(GARBAGE)))
def test_structured_never_crashes_on_garbage(garbage):
    provider = ScriptedProvider([garbage] * 3)
    client = LLMClient(provider, sleep=lambda s: None)
    with pytest.raises(OutputInvalid) as info:
        client.structured([{"role": "user", "content": "go"}], Sketch, phase="p", max_repairs=2)
    assert len(info.value.attempts) == 3 and len(provider.requests) == 3
    # the echoed reply is cut, so repair prompts stay bounded
    assert all(sum(len(m.content) for m in r.messages) < 40_000 for r in provider.requests)


def test_structured_root_list_schema():
    Names = RootModel[list[str]]
    client = LLMClient(ScriptedProvider(['Names: ["wood", "stone"]']))
    assert client.structured([{"role": "user", "content": "go"}], Names, phase="p").root == [
        "wood",
        "stone",
    ]


def test_describe_error_is_concise():
    try:
        Sketch.model_validate({"name": 1, **{f"k{i}": i for i in range(20)}})
    except ValueError as exc:
        text = describe_error(exc, max_errors=3)
    assert text.startswith("name: Input should be a valid string; count: Field required")
    assert "\n" not in text
    assert describe_error(ValueError("x" * 5000)).endswith("...")


FENCE_RE = re.compile(r"```[ \t]*([A-Za-z0-9_+.-]*)[^\n]*\n(.*?)```", re.DOTALL)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="`\n ajs{}1", max_size=40))
def test_fence_scan_finds_what_the_fence_pattern_finds(text):
    """The one-pass scanner agrees with the obvious (but quadratic) regular expression."""
    assert fenced_blocks(text) == FENCE_RE.findall(text)
