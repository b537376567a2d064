"""Find the JSON in a model's reply and describe what is wrong with it, concisely.

Models wrap JSON in prose and code fences; :func:`extract_json` tolerates that and
never evaluates anything: it only ever calls ``json`` to decode. :func:`describe_error`
turns a pydantic or ``check`` failure into the short text a repair prompt quotes back.
"""

from __future__ import annotations

import json
import re
from typing import Any, Literal

from pydantic import ValidationError

Want = Literal["any", "object", "array"]

_FENCE_TAG = re.compile(r"[ \t]*([A-Za-z0-9_+.-]*)")
_DECODER = json.JSONDecoder()
MAX_SCAN_CHARS = 2_000_000
"""Longer replies are cut before scanning: no model answer we want is that long."""
MAX_CANDIDATES = 200
"""At most this many ``{``/``[`` positions are tried, so garbage costs bounded time."""


def _decode(text: str, start: int = 0) -> tuple[Any, int] | None:
    """(value, end) of the JSON value starting at ``text[start]``, or None."""
    try:
        return _DECODER.raw_decode(text, start)
    except (ValueError, RecursionError):
        return None


def _fits(value: Any, want: Want) -> bool:
    if want == "object":
        return isinstance(value, dict)
    if want == "array":
        return isinstance(value, list)
    return True


def _whole(text: str, want: Want) -> tuple[bool, Any]:
    """The text as one JSON value (surrounding whitespace allowed)."""
    stripped = text.strip()
    found = _decode(stripped)
    if found is not None and found[1] == len(stripped) and _fits(found[0], want):
        return True, found[0]
    return False, None


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(tag, body) of each fenced block: three backticks, a tag and the rest of the line,
    then the body up to the next three backticks. One forward pass (a regular
    expression for this backtracks quadratically on long runs of backticks)."""
    blocks, pos = [], 0
    while len(blocks) < MAX_CANDIDATES:
        start = text.find("```", pos)
        if start < 0:
            break
        line_end = text.find("\n", start + 3)
        if line_end < 0:
            break
        close = text.find("```", line_end + 1)
        if close < 0:
            break
        tag = _FENCE_TAG.match(text, start + 3, line_end).group(1)
        blocks.append((tag, text[line_end + 1 : close]))
        pos = close + 3
    return blocks


def _from_fences(text: str, want: Want) -> tuple[bool, Any]:
    """A ```json block first, then any fenced block."""
    blocks = [(tag.lower(), body) for tag, body in fenced_blocks(text)]
    ordered = [b for t, b in blocks if t == "json"] + [b for t, b in blocks if t != "json"]
    for body in ordered:
        ok, value = _whole(body, want)
        if ok:
            return True, value
    return False, None


def _first_embedded(text: str, want: Want) -> tuple[bool, Any]:
    """The first position where a whole ``{...}`` or ``[...]`` decodes."""
    openers = "{" if want == "object" else "[" if want == "array" else "{["
    tried = 0
    for index, char in enumerate(text):
        if char not in openers:
            continue
        tried += 1
        if tried > MAX_CANDIDATES:
            break
        found = _decode(text, index)
        if found is not None and _fits(found[0], want):
            return True, found[0]
    return False, None


def extract_json(text: str, *, want: Want = "any") -> Any:
    """The JSON value in a model reply: the whole text, a fenced block, or the first
    embedded ``{...}``/``[...]`` (leading prose is fine). ``want`` restricts the kind.

    Raises ValueError with a one-line reason when there is none.
    """
    if not isinstance(text, str):
        raise ValueError(f"expected the reply as text, got {type(text).__name__}")
    if not text.strip():
        raise ValueError("the reply is empty; expected JSON")
    body = text[:MAX_SCAN_CHARS]
    for strategy in (_whole, _from_fences, _first_embedded):
        ok, value = strategy(body, want)
        if ok:
            return value
    kind = {"any": "JSON object or array", "object": "JSON object", "array": "JSON array"}[want]
    raise ValueError(f"no valid {kind} found in the reply ({len(text)} characters)")


def want_for_schema(json_schema: dict[str, Any]) -> Want:
    """What kind of JSON value a pydantic schema's top level expects."""
    kind = json_schema.get("type")
    if kind == "object":
        return "object"
    if kind == "array":
        return "array"
    return "any"


def describe_error(exc: Exception, max_errors: int = 8, max_chars: int = 1500) -> str:
    """A concise, one-paragraph account of a validation or ``check`` failure."""
    if isinstance(exc, ValidationError):
        errors = exc.errors(include_url=False, include_input=False)
        parts = []
        for error in errors[:max_errors]:
            location = ".".join(str(part) for part in error.get("loc", ())) or "(top level)"
            parts.append(f"{location}: {error.get('msg', 'invalid')}")
        if len(errors) > max_errors:
            parts.append(f"... and {len(errors) - max_errors} more errors")
        text = "; ".join(parts)
    else:
        text = str(exc) or type(exc).__name__
    flat = " ".join(text.split())
    return flat if len(flat) <= max_chars else flat[: max_chars - 3] + "..."
