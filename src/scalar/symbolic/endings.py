"""How an episode ended, read from z at its last step.

One vocabulary for trajectory analysis (a failed execution's cause) and evaluation
(``scalar eval`` and the curves: why a policy's episodes end). Health reaches 0 in
Craftax by damage (mobs, arrows), by a need at 0 draining it, or at once on lava.
"""

from __future__ import annotations

import numpy as np

from scalar.symbolic.registry import UNSEEN_DISTANCE, FactorRegistry

NEEDS = ("food", "drink", "energy")
"""The intrinsics that drain health when they reach 0."""


def failure_cause(z_end: dict[str, float], nearest: dict[str, float]) -> tuple[str, str | None]:
    """("death", lava; else the need that ran out; else "health", i.e. damage) or
    ("timeout", None) while health is left. Lava ends the episode at once with health
    0 whatever the needs: the agent stood on it (its nearest lava at distance 0), which
    no other death does."""
    if z_end.get("intrinsic:health", 1.0) > 0:
        return "timeout", None
    if nearest.get("closest:LAVA", UNSEEN_DISTANCE) <= 0:
        return "death", "lava"
    for need in NEEDS:
        if z_end.get(f"intrinsic:{need}", 1.0) <= 0:
            return "death", need
    return "death", "health"


def episode_ends(
    registry: FactorRegistry,
    z_end: np.ndarray,
    ended: np.ndarray,
    asleep: np.ndarray,
    length: np.ndarray,
    success: np.ndarray | None = None,
) -> dict:
    """How each of N evaluation episodes ended, from z after its last step (N, D).

    ``ended``: the episode ended within the step cap (else it is ``running``);
    ``success``: it ended because the goal was reached (SCALAR's plans). Returns
    ``ends`` (counts of ``success``, ``death (CAUSE)``, ``timeout`` (the game's own
    time limit), ``running``; they sum to N) and ``deaths`` (how many, the share
    asleep in the step that killed them, their mean length and needs at death)."""
    names = [f.name for f in registry.factors]
    keep = [i for i, n in enumerate(names) if n.startswith("intrinsic:") or n == "closest:LAVA"]
    success = np.zeros_like(ended) if success is None else success
    ends: dict[str, int] = {}
    dead = np.zeros(len(ended), bool)
    for e in range(len(ended)):
        if success[e]:
            label = "success"
        elif not ended[e]:
            label = "running"
        else:
            z = {names[i]: float(z_end[e, i]) for i in keep}
            outcome, cause = failure_cause(z, z)
            label = f"death ({cause})" if outcome == "death" else "timeout"
            dead[e] = outcome == "death"
        ends[label] = ends.get(label, 0) + 1
    deaths: dict = {"count": int(dead.sum())}
    if dead.any():
        deaths["asleep"] = float(asleep[dead].mean())
        deaths["length_mean"] = float(length[dead].mean())
        deaths["needs"] = {
            need: float(z_end[dead, names.index(f"intrinsic:{need}")].mean()) for need in NEEDS
        }
    order = sorted(ends.items(), key=lambda kv: (-kv[1], kv[0]))
    return {"ends": dict(order), "deaths": deaths}


def ends_text(result: dict) -> str | None:
    """One line on how an evaluation's episodes ended, or None if it does not say (an
    evaluation from before endings were kept, or a damaged record: what is not a
    number is left out)."""
    ends = result.get("ends")
    if not isinstance(ends, dict):
        return None
    counts = [f"{k} {v}" for k, v in ends.items() if _number(v)]
    if not counts:
        return None
    text = "episodes ended: " + ", ".join(counts)
    deaths = result.get("deaths")
    deaths = deaths if isinstance(deaths, dict) else {}
    needs = deaths.get("needs")
    parts = (
        [f"{k} {v:.1f}" for k, v in needs.items() if _number(v)] if isinstance(needs, dict) else []
    )
    if _number(deaths.get("asleep")):
        parts.append(f"asleep {deaths['asleep']:.0%}")
    if _number(deaths.get("length_mean")):
        parts.append(f"{deaths['length_mean']:.0f} steps")
    if parts and _number(deaths.get("count")) and deaths["count"] > 0:
        text += "; at death (mean): " + ", ".join(parts)
    return text


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
