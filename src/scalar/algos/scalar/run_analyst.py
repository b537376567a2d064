"""Which analyst a run uses: symbolic with ``--llm none``, an LLM (cross-checked) otherwise."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from scalar.analysis.revision import Analyst, CrossChecked, NoOpAnalyst
from scalar.analysis.symbolic_analyst import SymbolicAnalyst
from scalar.symbolic.registry import FactorRegistry


@dataclass(frozen=True)
class LLMSettings:
    """The ``--llm*`` flags of a run (config.json); API keys are never part of it."""

    spec: str = "none"
    """``none``, ``openai:MODEL`` or ``anthropic:MODEL``."""
    base_url: str | None = None
    offline: bool = False
    """Replay from the cache only; a miss is an error, never a call."""
    budget_usd: float | None = None
    cache: str | None = None
    """SQLite response cache; None: RUN_DIR/llm_cache.sqlite."""
    price_in: float | None = None
    """USD per 1M input tokens, for a model the price table lacks."""
    price_out: float | None = None


def build_analyst(
    llm: LLMSettings,
    enabled: bool,
    registry: FactorRegistry,
    run_path: Path,
    survival_needs: str = "first",
) -> Analyst:
    """The analyst of a run; the LLM client logs to RUN_DIR/llm_calls.jsonl.
    ``survival_needs``: what a survival review pays for (SURVIVAL_REVIEWS), for the
    symbolic analyst and for an LLM's ``learn_survival`` answer alike."""
    if not enabled:
        return NoOpAnalyst()
    symbolic = SymbolicAnalyst(registry, survival_needs=survival_needs)
    if llm.spec == "none":
        return symbolic
    from scalar.llm import make_client
    from scalar.llm.llm_analyst import LLMAnalyst

    client = make_client(
        llm.spec,
        base_url=llm.base_url,
        cache_path=Path(llm.cache) if llm.cache else run_path / "llm_cache.sqlite",
        log_path=run_path / "llm_calls.jsonl",
        offline=llm.offline,
        budget_usd=llm.budget_usd,
        price_in=llm.price_in,
        price_out=llm.price_out,
    )
    return CrossChecked(LLMAnalyst(client, registry, survival_needs=survival_needs), symbolic)
