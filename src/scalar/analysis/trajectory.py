"""Recorded skill executions (§3.4): what the agent had, did and ended with.

An :class:`Execution` is one run of one plan step, from the step it became active to
the step it terminated (success) or its episode ended (failure). It holds z_start,
every timestep where a countable factor (inventory, achievements, intrinsics,
levels) changed with the action taken, z_end and a count of each action; ``render``
turns it into the ACTION SUMMARY / TIMESTEPS WITH CHANGES text of the paper's
analysis prompts. Host code: built from the arrays of :mod:`scalar.algos.scalar.record`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Literal

ExecutionEnd = Literal["success", "death", "timeout", "unfinished"]
"""unfinished: still running when the recording ended (a failure to finish in time)."""

COUNTED_KINDS = ("inventory", "achievement", "intrinsic", "level")
"""Factor kinds whose changes a record keeps (closest-block distances are summarised)."""


@dataclass(frozen=True)
class Change:
    """One timestep where a counted factor changed."""

    t: int
    """Steps since the execution began (0 = its first action)."""
    action: str
    deltas: dict[str, float]
    """factor -> new value minus old value (non-zero only)."""


@dataclass(frozen=True)
class Execution:
    skill: str
    n: int
    """The count parameter the plan ran the skill with."""
    outcome: ExecutionEnd
    z_start: dict[str, float]
    """Counted factors when the skill became active."""
    z_end: dict[str, float]
    changes: tuple[Change, ...]
    action_counts: dict[str, int]
    length: int
    restored: bool = False
    """The execution began at a restored frontier state (Frontier Checkpointing)."""
    death_cause: str | None = None
    """For deaths: the intrinsic that ran out (``food``...), or ``health`` (damage)."""
    nearest: dict[str, float] = field(default_factory=dict)
    """closest:<BLOCK> -> the smallest distance seen during the execution."""

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def consumed(self, factors: set[str] | None = None) -> dict[str, float]:
        """Per factor, the sum of all decreases during the execution (what was used up)."""
        return self._sum(lambda d: -d if d < 0 else 0.0, factors)

    def collected(self, factors: set[str] | None = None) -> dict[str, float]:
        """Per factor, the sum of all increases during the execution (gathered mid-skill)."""
        return self._sum(lambda d: d if d > 0 else 0.0, factors)

    def peak(self, factor: str) -> float:
        """The largest value ``factor`` had at any point of the execution."""
        value = best = self.z_start.get(factor, 0.0)
        for change in self.changes:
            value += change.deltas.get(factor, 0.0)
            best = max(best, value)
        return best

    def _sum(self, part, factors) -> dict[str, float]:
        out: dict[str, float] = {}
        for change in self.changes:
            for name, delta in change.deltas.items():
                if (factors is None or name in factors) and part(delta):
                    out[name] = out.get(name, 0.0) + part(delta)
        return out

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Execution:
        changes = tuple(Change(**c) for c in d["changes"])
        return cls(**{**d, "changes": changes})


def _fmt(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:.2f}"


def _nonzero(z: dict[str, float]) -> str:
    items = [f"{k}={_fmt(v)}" for k, v in z.items() if v and not k.startswith("intrinsic:")]
    intrinsics = [f"{k}={_fmt(v)}" for k, v in z.items() if k.startswith("intrinsic:")]
    return ", ".join(items + intrinsics) or "(nothing)"


Owner = Callable[[Change], "str | None"]
"""Names the other skill a change belongs to (:class:`scalar.analysis.attribution.Attribution`)."""


def render(execution: Execution, max_changes: int = 60, owner: Owner | None = None) -> str:
    """The paper's trajectory text: ACTION SUMMARY, then TIMESTEPS WITH CHANGES.

    With ``owner``, a change that is another skill's work says whose it is, so an LLM
    analyst reads the same attribution as the symbolic one.
    """
    e = execution
    lines = [
        f"SKILL: {e.skill} (n={e.n})",
        f"OUTCOME: {e.outcome}"
        + (f" ({e.death_cause})" if e.death_cause else "")
        + f" after {e.length} steps"
        + (", started at a saved frontier" if e.restored else ""),
        f"START STATE: {_nonzero(e.z_start)}",
        "",
        "ACTION SUMMARY:",
    ]
    for action, count in Counter(e.action_counts).most_common():
        lines.append(f"  {action}: {count}")
    lines += ["", "TIMESTEPS WITH CHANGES:"]
    shown = e.changes[:max_changes]
    for change in shown:
        deltas = ", ".join(f"{k} {'+' if d > 0 else ''}{_fmt(d)}" for k, d in change.deltas.items())
        who = owner(change) if owner else None
        note = f"  [{who}'s work, not this skill's]" if who else ""
        lines.append(f"  t={change.t} action={change.action}: {deltas}{note}")
    if len(e.changes) > len(shown):
        lines.append(f"  ... {len(e.changes) - len(shown)} more changes not shown")
    if not e.changes:
        lines.append("  (none)")
    lines += ["", f"END STATE: {_nonzero(e.z_end)}"]
    if e.nearest and not e.success:
        seen = ", ".join(f"{k}={_fmt(v)}" for k, v in sorted(e.nearest.items()))
        lines.append(f"CLOSEST DISTANCE REACHED: {seen}")
    return "\n".join(lines)


def render_many(executions: list[Execution], limit: int = 10, owner: Owner | None = None) -> str:
    """Several executions, numbered, for one prompt."""
    shown = executions[:limit]
    parts = [f"--- Execution {i + 1} ---\n{render(e, owner=owner)}" for i, e in enumerate(shown)]
    return "\n\n".join(parts)
