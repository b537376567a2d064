"""The count-expression parser: accepted forms, rejections with field and text, no code execution."""

from __future__ import annotations

import ast
import builtins
import re
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scalar.skills.expressions import (
    EXPRESSION_PATTERN,
    CountExpr,
    ExpressionError,
    parse_count_expr,
)

SRC = Path(__file__).resolve().parents[2] / "src" / "scalar"

VALID = [
    ("lambda n: n", 1, 0),
    ("lambda n: 1", 0, 1),
    ("lambda n: 2*n + 1", 2, 1),
    ("lambda n: 0*n + 3", 0, 3),
    ("lambda n: 1*n + 0", 1, 0),
    ("lambda n: 3*n", 3, 0),
    ("lambda n: n + 4", 1, 4),
    ("lambda n: 0.5*n + 1.25", Fraction(1, 2), Fraction(5, 4)),
    ("  lambda   n :2 * n+1  ", 2, 1),
    ("lambda\tn:\n n", 1, 0),
    ("lambda n: 10", 0, 10),
]


@pytest.mark.parametrize(("text", "a", "b"), VALID)
def test_accepted_forms(text: str, a: object, b: object) -> None:
    expr = parse_count_expr(text)
    assert (expr.a, expr.b) == (Fraction(a), Fraction(b))
    assert re.match(EXPRESSION_PATTERN, text), "the JSON Schema pattern must accept it too"


MALFORMED = [
    ("", "ended early"),
    ("n", "expected 'lambda'"),
    ("lambda: n", "the parameter n"),
    ("lambda x: x", "must be named n"),
    ("lambda n n", "expected ':'"),
    ("lambda n:", "ended early"),
    ("lambdan: n", "expected 'lambda'"),
    ("lambda n: n - 1", "cannot be negative"),
    ("lambda n: -2*n", "cannot be negative"),
    ("lambda n: n**2", "unexpected '*'"),
    ("lambda n: n*2", "unexpected '*'"),
    ("lambda n: 1 + n", "n term first"),
    ("lambda n: n + n", "only one n term"),
    ("lambda n: 1 + 2", "n term first"),
    ("lambda n: 2*n + 1 + 1", "unexpected '+'"),
    ("lambda n: (n)", "unexpected character '('"),
    ("lambda n: m", "unknown name 'm'"),
    ("lambda n: 2*m", "expected n after '*'"),
    ("lambda n: 2 *", "expected n after '*'"),
    ("lambda n: n +", "ended early"),
    ("lambda n: 1.", "unexpected character '.'"),
    ("lambda n: 1e3", "unexpected 'e3'"),
    ("lambda n: n / 2", "unexpected character '/'"),
    ("lambda n: abs(n)", "unknown name 'abs'"),
    ("lambda n: n if n else 1", "unexpected 'if'"),
    ("lambda n: n; 1", "unexpected character ';'"),
    ("lambda n: n # comment", "unexpected character '#'"),
    ("lambda n: n.real", "unexpected character '.'"),
    ("lambda n: 20000*n", "larger than"),
    ("lambda n: " + "1" * 200, "longer than"),
    ("lambda n: ٣", "unexpected character"),
    ("def f(n): return n", "expected 'lambda'"),
]


@pytest.mark.parametrize(("text", "reason"), MALFORMED)
def test_malformed_expressions_name_field_and_text(text: str, reason: str) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_count_expr(text, path="skills[2].requirements.wood")
    message = str(info.value)
    assert message.startswith("skills[2].requirements.wood: malformed count expression")
    assert reason in message
    assert text[:20] in message
    if reason not in ("larger than", "longer than"):  # limits the regex cannot express
        assert not re.match(EXPRESSION_PATTERN, text), "the JSON Schema pattern must reject it too"


@pytest.mark.parametrize("value", [3, 2.5, None, ["lambda n: n"], {"a": 1}, True])
def test_non_strings_are_rejected(value: object) -> None:
    with pytest.raises(ExpressionError, match="expected a string"):
        parse_count_expr(value, path="gain.wood.expression")


INJECTIONS = [
    "lambda n: __import__('os').system('touch {marker}')",
    'lambda n: exec(\'open("{marker}", "w")\')',
    "lambda n: eval('1')",
    "lambda n: (lambda: open('{marker}', 'w'))()",
    "lambda n: [c for c in ().__class__.__base__.__subclasses__()]",
    "lambda n: n\nimport os",
    "lambda n: __builtins__",
]


@pytest.mark.parametrize("template", INJECTIONS)
def test_code_injection_is_rejected_and_never_run(
    template: str, tmp_path: Path, monkeypatch
) -> None:
    marker = tmp_path / "pwned"
    text = template.format(marker=marker)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("the parser must never evaluate code")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    monkeypatch.setattr(builtins, "compile", forbidden)
    with pytest.raises(ExpressionError):
        parse_count_expr(text, path="requirements.wood")
    assert not marker.exists()


def test_no_eval_or_exec_in_skills_or_planner_source() -> None:
    """Scan the code (not the docstrings) of the host layer for dynamic evaluation."""
    builtin_names = {"eval", "exec", "compile", "__import__"}
    attributes = {"eval", "exec", "literal_eval", "__import__"}  # builtins.eval, ast.literal_eval
    files = sorted((SRC / "skills").glob("*.py")) + sorted((SRC / "planner").glob("*.py"))
    assert len(files) >= 10
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                func = node.func
                if isinstance(func, ast.Name):
                    assert func.id not in builtin_names, (
                        f"{path.name}:{node.lineno} calls {func.id}"
                    )
                if isinstance(func, ast.Attribute):
                    assert func.attr not in attributes, (
                        f"{path.name}:{node.lineno} calls .{func.attr}"
                    )


def test_rounding_and_canonical_text() -> None:
    expr = parse_count_expr("lambda n: 0.5*n + 1")
    assert expr(3) == Fraction(5, 2)
    assert (expr.ceil(3), expr.floor(3)) == (3, 2)
    assert str(CountExpr.linear(1, 0)) == "lambda n: n"
    assert str(CountExpr.constant(1)) == "lambda n: 1"
    assert str(CountExpr.linear(2, 1)) == "lambda n: 2*n + 1"
    assert str(parse_count_expr("lambda n: 0*n + 4")) == "lambda n: 4"


decimals = st.decimals(min_value=0, max_value=500, places=2, allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None)
@given(a=decimals, b=decimals, spaces=st.sampled_from(["", " ", "  ", "\t"]))
def test_round_trip_through_text(a, b, spaces: str) -> None:
    text = f"lambda n:{spaces}{a}{spaces}*{spaces}n{spaces}+{spaces}{b}"
    expr = parse_count_expr(text)
    assert (expr.a, expr.b) == (Fraction(str(a)), Fraction(str(b)))
    assert parse_count_expr(str(expr)) == expr


fine = st.decimals(min_value=0, max_value=100, places=15, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(a=fine, b=fine)
def test_many_decimal_places_survive_saving(a, b) -> None:
    """What validates stays readable once saved: no e-notation, the exact value back."""
    expr = parse_count_expr(f"lambda n: {a:f}*n + {b:f}")
    text = str(expr)
    assert "e" not in text.replace("lambda", "")
    assert parse_count_expr(text) == expr


def test_ratios_that_never_terminate_are_written_as_plain_decimals() -> None:
    text = str(CountExpr(Fraction(2, 3), Fraction(1, 7)))
    assert "e" not in text.replace("lambda", "")
    back = parse_count_expr(text)
    assert abs(back.a - Fraction(2, 3)) < Fraction(1, 10**15)
    assert str(CountExpr.constant(Fraction(1, 10**11))) == "lambda n: 0.00000000001"


@pytest.mark.parametrize("digits", [33, 5000, 100_000])
def test_huge_numbers_are_one_clean_error(digits: int) -> None:
    with pytest.raises(ExpressionError, match="characters"):
        parse_count_expr(f"lambda n: {'9' * digits}")
