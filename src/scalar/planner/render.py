"""Plans as text (one line per step, with the running inventory) and as JSON-ready dicts."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from scalar.planner.plan import Plan, PlanStep
from scalar.symbolic.registry import FactorRegistry, get_registry


def step_label(step: PlanStep) -> str:
    """``Make Wood Pickaxe(1)``, with folded ephemeral skills as ``[+ Place Table]``."""
    folded = ", ".join(name for name, _ in step.absorbed)
    return f"{step.skill}({step.n})" + (f" [+ {folded}]" if folded else "")


def inventory_text(state: Mapping[str, int], registry: FactorRegistry) -> str:
    """Non-empty inventory in registry order: ``wood 3, wood_pickaxe``."""
    parts = []
    for factor in registry.of_kind("inventory"):
        value = state.get(factor.name, 0)
        if value > 0:
            parts.append(factor.name if factor.binary else f"{factor.name} {value}")
    return ", ".join(parts) or "(empty)"


def _totals_text(totals: Mapping[str, int], registry: FactorRegistry) -> str:
    ordered = [f.name for f in registry.factors if f.name in totals]
    return ", ".join(f"{k} {totals[k]}" for k in ordered) or "nothing"


def plan_text(result: Plan, kb_label: str = "", goal_text: str = "") -> str:
    """Human-readable plan: header, numbered steps with inventory after each, totals."""
    registry = get_registry(result.env)
    mode = "merged into their users (D.2)" if result.merge_ephemeral else "explicit steps"
    goal = (
        f"{goal_text} ({result.goal})"
        if goal_text and goal_text != str(result.goal)
        else result.goal
    )
    header = f"Plan for {goal} on {result.env}"
    lines = [header + (f" with {kb_label}" if kb_label else ""), f"Ephemeral skills: {mode}"]
    labels = [step_label(s) for s in result.steps]
    width = max([len(x) for x in labels] + [4])
    lines.append(f"  {'#':>2}  {'layer':>5}  {'step':<{width}}  inventory after")
    for i, (step, label, state) in enumerate(zip(result.steps, labels, result.states, strict=True)):
        lines.append(
            f"  {i + 1:>2}  {step.layer:>5}  {label:<{width}}  {inventory_text(state, registry)}"
        )
    if not result.steps:
        lines.append("  (the goal already holds in the initial state)")
    lines.append(f"Collected: {_totals_text(result.gathered, registry)}")
    lines.append(f"Consumed:  {_totals_text(result.consumed, registry)}")
    return "\n".join(lines)


def plan_dict(result: Plan) -> dict[str, Any]:
    """JSON-ready description of a plan (``scalar plan --json``)."""
    registry = get_registry(result.env)
    inventory = {f.name for f in registry.of_kind("inventory")}
    steps = []
    for i, (step, state) in enumerate(zip(result.steps, result.states, strict=True)):
        steps.append(
            {
                "index": i + 1,
                "skill": step.skill,
                "n": step.n,
                "layer": step.layer,
                "absorbed": [{"skill": name, "n": n} for name, n in step.absorbed],
                "requirements": dict(step.requirements),
                "consumption": dict(step.consumption),
                "gain": dict(step.gain),
                "inventory_after": {k: v for k, v in state.items() if k in inventory and v > 0},
            }
        )
    return {
        "env": result.env,
        "goal": str(result.goal),
        "merge_ephemeral": result.merge_ephemeral,
        "steps": steps,
        "collected": dict(result.gathered),
        "consumed": dict(result.consumed),
        "final_state": {k: v for k, v in result.final_state.items() if v > 0},
    }
