"""Budget: prices, pessimistic estimates, refusals and per-phase totals."""

from __future__ import annotations

import pytest

from scalar.llm import Budget, BudgetExceeded, Message, Request, Usage
from scalar.llm.budget import estimate_input_tokens


def request(chars: int, max_tokens: int) -> Request:
    return Request(messages=(Message("user", "x" * chars),), max_tokens=max_tokens)


def test_prices_match_longest_prefix_and_unknown_is_free():
    budget = Budget()
    assert budget.price("gpt-4o") == (2.50, 10.00)
    assert budget.price("gpt-4o-mini-2024-07-18") == (0.15, 0.60)
    assert budget.price("claude-sonnet-4-5-20250929") == (3.00, 15.00)
    assert budget.price("llama3.1:8b") == (0.0, 0.0)


def test_explicit_prices_override_the_table():
    assert Budget(price_in=1.0, price_out=2.0).price("gpt-4o") == (1.0, 2.0)
    assert Budget(price_out=2.0).price("gpt-4o") == (2.50, 2.0)
    assert Budget(prices={"mine": (4.0, 8.0)}).price("mine-v2") == (4.0, 8.0)


def test_estimate_is_chars_over_four_plus_max_tokens():
    assert estimate_input_tokens(request(10, 1)) == 3
    budget = Budget(price_in=1.0, price_out=1.0)
    assert budget.estimate("m", request(4000, 1000)) == pytest.approx(2000 / 1e6)


def test_check_refuses_only_past_the_limit():
    budget = Budget(0.003, price_in=1.0, price_out=1.0)
    assert budget.check("m", request(4000, 1000)) == pytest.approx(0.002)
    budget.record("propose", "m", Usage(1000, 500))  # $0.0015
    with pytest.raises(BudgetExceeded, match=r"limit of \$0\.0030"):
        budget.check("m", request(4000, 1000))
    budget.check("m", request(4, 1000))  # 0.0015 + 0.001 fits


def test_without_a_limit_nothing_is_refused():
    Budget(None, price_in=100.0, price_out=100.0).check("m", request(10**6, 10**6))
    Budget(None).check("unpriced-local-model", request(10**6, 10**6))


def test_a_limit_refuses_a_model_with_no_price_unless_priced_explicitly():
    with pytest.raises(BudgetExceeded, match="no price known for model 'llama3.1:8b'"):
        Budget(5.0).check("llama3.1:8b", request(10, 10))
    with pytest.raises(BudgetExceeded, match="--llm-price-in and --llm-price-out"):
        Budget(5.0, price_in=1.0).check("llama3.1:8b", request(10, 10))  # half a price
    Budget(5.0, price_in=0.0, price_out=0.0).check("llama3.1:8b", request(10, 10))  # free, said so
    Budget(5.0).check("gpt-4o-2024-08-06", request(10, 10))  # in the table


def test_phase_totals_count_hits_without_cost():
    budget = Budget(price_in=1.0, price_out=1.0)
    budget.record("propose", "m", Usage(100, 10))
    budget.record("propose", "m", Usage(100, 10), cached=True)
    budget.record("analyze", "m", Usage(5, 5))
    assert budget.summary() == {
        "propose": {
            "calls": 2,
            "cached": 1,
            "input_tokens": 100,
            "output_tokens": 10,
            "cost_usd": pytest.approx(110 / 1e6),
        },
        "analyze": {
            "calls": 1,
            "cached": 0,
            "input_tokens": 5,
            "output_tokens": 5,
            "cost_usd": pytest.approx(10 / 1e6),
        },
    }
    assert budget.spent_usd == pytest.approx(120 / 1e6)


def test_negative_limit_is_rejected():
    with pytest.raises(ValueError):
        Budget(-1.0)
