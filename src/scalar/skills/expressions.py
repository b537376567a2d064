"""Count expressions: the tiny ``lambda n: a*n + b`` language of skill specs.

The LLM writes requirements, consumption and gains as strings such as
``"lambda n: 2*n + 1"``. They are data, not code: a hand-written tokenizer and
parser turn them into a :class:`CountExpr` with exact rational coefficients, and
nothing is ever passed to ``eval`` or ``exec``. Accepted bodies, with any
whitespace and integer or decimal numbers: ``a*n + b``, ``a*n``, ``n + b``,
``n`` and ``b``. Everything else (other names, calls, attributes, minus signs,
powers, brackets) is rejected with the offending text and position.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from fractions import Fraction

MAX_EXPRESSION_LENGTH = 120
"""Longer strings are rejected before tokenizing."""

MAX_COEFFICIENT = Fraction(10_000)
"""Largest coefficient or constant accepted; counts in Craftax are far smaller."""
MAX_NUMBER_TEXT = 32
"""Longest number text accepted (digits and point): bounds the work a hostile KB causes."""

EXPRESSION_PATTERN = (
    r"^\s*lambda\s+n\s*:\s*"
    r"(?:(?:[0-9]+(?:\.[0-9]+)?\s*\*\s*)?n(?:\s*\+\s*[0-9]+(?:\.[0-9]+)?)?|[0-9]+(?:\.[0-9]+)?)\s*$"
)
"""The same grammar as a regular expression, for JSON Schema ``pattern``."""

_TOKEN_RE = re.compile(
    r"\s*(?:(?P<num>[0-9]+(?:\.[0-9]+)?)|(?P<name>[A-Za-z_][A-Za-z_0-9]*)|(?P<op>[:*+]))"
)


class ExpressionError(ValueError):
    """A count expression that is not of the form ``lambda n: a*n + b``."""

    def __init__(self, text: str, reason: str, path: str = "") -> None:
        self.text = text
        self.reason = reason
        self.path = path
        where = f"{path}: " if path else ""
        super().__init__(
            f"{where}malformed count expression {text!r}: {reason} "
            f"(expected 'lambda n: a*n + b', 'lambda n: n' or 'lambda n: 1')"
        )


@dataclass(frozen=True)
class CountExpr:
    """``lambda n: a*n + b`` with exact non-negative rational ``a`` and ``b``."""

    a: Fraction = Fraction(0)
    """Amount per unit of the count parameter n."""
    b: Fraction = Fraction(0)
    """Fixed amount, independent of n."""

    def __call__(self, n: int) -> Fraction:
        return self.a * n + self.b

    def ceil(self, n: int) -> int:
        """Smallest integer at least a*n + b: what a requirement or consumption needs."""
        return math.ceil(self(n))

    def floor(self, n: int) -> int:
        """Largest integer at most a*n + b: what a gain can be relied on to give."""
        return math.floor(self(n))

    def __str__(self) -> str:
        a, b = _fmt(self.a), _fmt(self.b)
        if self.a == 0:
            return f"lambda n: {b}"
        linear = "n" if self.a == 1 else f"{a}*n"
        return f"lambda n: {linear}" if self.b == 0 else f"lambda n: {linear} + {b}"

    @classmethod
    def constant(cls, value: int | str | Fraction) -> CountExpr:
        return cls(Fraction(0), Fraction(value))

    @classmethod
    def linear(cls, a: int | str | Fraction = 1, b: int | str | Fraction = 0) -> CountExpr:
        return cls(Fraction(a), Fraction(b))


def _fmt(value: Fraction) -> str:
    """Plain decimal text of a coefficient, never e-notation (which the parser rejects).

    Exact for every terminating decimal (whatever the parser read, however many
    places); a ratio that does not terminate (2/3, from a revision) gets 17 places.
    """
    if value.denominator == 1:
        return str(value.numerator)
    places = _decimal_places(value.denominator)
    if places is None:
        return f"{float(value):.17f}".rstrip("0")
    scaled = value.numerator * 10**places // value.denominator
    whole, frac = divmod(scaled, 10**places)
    return f"{whole}.{str(frac).zfill(places).rstrip('0')}"


def _decimal_places(denominator: int) -> int | None:
    """Places of the decimal expansion of 1/denominator, None if it never ends."""
    twos = fives = 0
    while denominator % 2 == 0:
        denominator //= 2
        twos += 1
    while denominator % 5 == 0:
        denominator //= 5
        fives += 1
    return max(twos, fives) if denominator == 1 else None


def _tokenize(text: str) -> list[tuple[str, str, int]]:
    """Split into (kind, text, column) tokens; an unknown character becomes a 'bad' token.

    Bad tokens are reported by the parser when it reaches them, so the first
    problem in reading order (often an unknown name) is the one named.
    """
    tokens: list[tuple[str, str, int]] = []
    pos = 0
    while text[pos:].strip():
        match = _TOKEN_RE.match(text, pos)
        if match is None:
            col = len(text) - len(text[pos:].lstrip())
            tokens.append(("bad", text[col], col))
            pos = col + 1
            continue
        kind = match.lastgroup or ""
        tokens.append((kind, match.group(kind), match.start(kind)))
        pos = match.end()
    return tokens


class _Parser:
    """Recursive-descent parser over the token list (one token of lookahead)."""

    def __init__(self, text: str, path: str) -> None:
        self.text, self.path = text, path
        self.tokens = _tokenize(text)
        self.i = 0

    def fail(self, reason: str) -> ExpressionError:
        return ExpressionError(self.text, reason, self.path)

    def peek(self) -> tuple[str, str, int] | None:
        if self.i >= len(self.tokens):
            return None
        kind, value, col = self.tokens[self.i]
        if kind == "bad":
            hint = "; amounts cannot be negative" if value == "-" else ""
            raise self.fail(f"unexpected character {value!r} at column {col}{hint}")
        return self.tokens[self.i]

    def take(self, kind: str, value: str | None = None, what: str = "") -> str:
        token = self.peek()
        if token is None:
            raise self.fail(f"ended early; expected {what or value or kind}")
        tkind, tval, col = token
        if tkind != kind or (value is not None and tval != value):
            raise self.fail(
                f"unexpected {tval!r} at column {col}; expected {what or value or kind}"
            )
        self.i += 1
        return tval

    def number(self, text: str) -> Fraction:
        if len(text) > MAX_NUMBER_TEXT:
            raise self.fail(f"a number of {len(text)} characters (at most {MAX_NUMBER_TEXT})")
        value = Fraction(text)
        if value > MAX_COEFFICIENT:
            raise self.fail(f"coefficient {text} is larger than {MAX_COEFFICIENT}")
        return value

    def term(self) -> tuple[str, Fraction]:
        """One of ``NUMBER * n``, ``n`` or ``NUMBER``; returns ('n' or 'const', value)."""
        token = self.peek()
        if token is None:
            raise self.fail("ended early; expected a number or n")
        kind, value, col = token
        if kind == "name":
            if value != "n":
                raise self.fail(f"unknown name {value!r} at column {col}; only n is allowed")
            self.i += 1
            return "n", Fraction(1)
        coefficient = self.number(self.take("num", what="a number or n"))
        nxt = self.peek()
        if nxt is not None and nxt[1] == "*":
            self.i += 1
            self.take("name", "n", what="n after '*'")
            return "n", coefficient
        return "const", coefficient

    def parse(self) -> CountExpr:
        self.take("name", "lambda", what="'lambda'")
        parameter = self.take("name", what="the parameter n")
        if parameter != "n":
            raise self.fail(f"the parameter must be named n, not {parameter!r}")
        self.take("op", ":", what="':'")
        first_kind, first = self.term()
        a, b = (first, Fraction(0)) if first_kind == "n" else (Fraction(0), first)
        if self.peek() is not None:
            self.take("op", "+", what="'+' or the end")
            if first_kind != "n":
                raise self.fail("write the n term first, as in 'lambda n: a*n + b'")
            second_kind, second = self.term()
            if second_kind != "const":
                raise self.fail("only one n term is allowed")
            b = second
        token = self.peek()
        if token is not None:
            raise self.fail(f"unexpected {token[1]!r} at column {token[2]} after the expression")
        return CountExpr(a, b)


def parse_count_expr(text: object, path: str = "") -> CountExpr:
    """Parse ``"lambda n: a*n + b"`` (and its short forms) into a CountExpr.

    ``path`` names the field (e.g. ``skills[2].requirements.wood``) for the error.
    """
    if isinstance(text, CountExpr):
        return text
    if not isinstance(text, str):
        raise ExpressionError(repr(text), f"expected a string, got {type(text).__name__}", path)
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ExpressionError(
            text[:40] + "...", f"longer than {MAX_EXPRESSION_LENGTH} characters", path
        )
    return _Parser(text, path).parse()
