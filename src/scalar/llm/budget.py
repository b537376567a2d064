"""Token and cost accounting per phase, and the ``--llm-budget-usd`` ceiling.

Before a call the client asks :meth:`Budget.check` with a pessimistic estimate (prompt
characters / 4 in, ``max_tokens`` out); a call that could take spending past the limit
is refused with :class:`BudgetExceeded` and never made. After the call the actual usage
is recorded. Prices are USD per million tokens, from the table by model prefix or
from ``price_in``/``price_out`` (the ``--llm-price-in/--llm-price-out`` flags). With a
limit set, a model that has no price is refused rather than counted as free.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import asdict, dataclass

from scalar.llm.base import BudgetExceeded, Request, Usage

DEFAULT_PRICES: dict[str, tuple[float, float]] = {
    # model prefix: (USD per 1M input tokens, USD per 1M output tokens). List prices at
    # the time of writing; pass your own with ``prices=`` or ``price_in/price_out``.
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
    "gpt-4.1": (2.00, 8.00),
    "gpt-4.1-mini": (0.40, 1.60),
    "gpt-4.1-nano": (0.10, 0.40),
    "o3-mini": (1.10, 4.40),
    "o4-mini": (1.10, 4.40),
    "claude-3-5-haiku": (0.80, 4.00),
    "claude-3-5-sonnet": (3.00, 15.00),
    "claude-3-7-sonnet": (3.00, 15.00),
    "claude-sonnet-4": (3.00, 15.00),
    "claude-opus-4": (15.00, 75.00),
}


@dataclass
class PhaseUsage:
    """Totals for one phase (e.g. ``propose``, ``analyze``). Cache hits count as calls
    and in ``cached`` but add no tokens and no cost: nothing was spent on them."""

    calls: int = 0
    cached: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    cost_usd: float = 0.0

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def estimate_input_tokens(request: Request) -> int:
    """About four characters per token, rounded up."""
    chars = sum(len(m.content) for m in request.messages)
    return (chars + 3) // 4


class Budget:
    """Per-phase accounting with an optional spending limit in USD (None: no limit)."""

    def __init__(
        self,
        limit_usd: float | None = None,
        *,
        price_in: float | None = None,
        price_out: float | None = None,
        prices: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        if limit_usd is not None and limit_usd < 0:
            raise ValueError(f"budget limit must be >= 0 USD, got {limit_usd}")
        self.limit_usd = limit_usd
        self.price_in = price_in
        self.price_out = price_out
        self.prices = dict(DEFAULT_PRICES if prices is None else prices)
        self.phases: dict[str, PhaseUsage] = {}
        self._lock = threading.Lock()

    def priced(self, model: str) -> bool:
        """Whether both prices of ``model`` are known (explicitly or from the table)."""
        listed = any(model.startswith(prefix) for prefix in self.prices)
        return listed or (self.price_in is not None and self.price_out is not None)

    def price(self, model: str) -> tuple[float, float]:
        """(input, output) USD per 1M tokens: explicit prices, else the longest matching
        prefix in the table (so dated snapshots match), else (0, 0)."""
        matches = [prefix for prefix in self.prices if model.startswith(prefix)]
        table_in, table_out = self.prices[max(matches, key=len)] if matches else (0.0, 0.0)
        return (
            table_in if self.price_in is None else self.price_in,
            table_out if self.price_out is None else self.price_out,
        )

    def cost(self, model: str, usage: Usage) -> float:
        per_in, per_out = self.price(model)
        return (usage.input_tokens * per_in + usage.output_tokens * per_out) / 1e6

    def estimate(self, model: str, request: Request) -> float:
        """A pessimistic cost: the whole ``max_tokens`` is assumed to be generated."""
        return self.cost(model, Usage(estimate_input_tokens(request), request.max_tokens))

    @property
    def spent_usd(self) -> float:
        return sum(phase.cost_usd for phase in self.phases.values())

    def check(self, model: str, request: Request) -> float:
        """Raise :class:`BudgetExceeded` unless the estimated call fits; return the estimate."""
        estimate = self.estimate(model, request)
        if self.limit_usd is not None and not self.priced(model):
            raise BudgetExceeded(
                f"LLM budget: no price known for model {model!r}, so --llm-budget-usd cannot "
                "bound its spend; give --llm-price-in and --llm-price-out (USD per 1M tokens)"
            )
        if self.limit_usd is not None:
            spent = self.spent_usd
            if spent + estimate > self.limit_usd:
                raise BudgetExceeded(
                    f"LLM budget: spent ${spent:.4f} + this call up to ${estimate:.4f} "
                    f"would pass the limit of ${self.limit_usd:.4f} (--llm-budget-usd)"
                )
        return estimate

    def record(self, phase: str, model: str, usage: Usage, *, cached: bool = False) -> float:
        """Add one finished call to ``phase``; return its cost (0 for a cache hit)."""
        cost = 0.0 if cached else self.cost(model, usage)
        with self._lock:
            totals = self.phases.setdefault(phase, PhaseUsage())
            totals.calls += 1
            if cached:
                totals.cached += 1
            else:
                totals.input_tokens += usage.input_tokens
                totals.output_tokens += usage.output_tokens
                totals.cost_usd += cost
        return cost

    def summary(self) -> dict[str, dict[str, float | int]]:
        """Per-phase totals as plain dicts (JSON-ready)."""
        return {name: totals.to_dict() for name, totals in self.phases.items()}
