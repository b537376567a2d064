"""How an episode ended, read from z at its last step.

One vocabulary for trajectory analysis (a failed execution's cause) and evaluation
(``scalar eval`` and the curves: why a policy's episodes end). Health reaches 0 in
Craftax by damage (mobs, arrows), by a need at 0 draining it, or at once on lava.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from scalar.symbolic.registry import UNSEEN_DISTANCE, FactorRegistry

NEEDS = ("food", "drink", "energy")
"""The intrinsics that drain health when they reach 0."""


def failure_cause(
    z_end: dict[str, float], nearest: dict[str, float], ran_out: Sequence[str] = NEEDS
) -> tuple[str, str | None]:
    """("death", lava; else the need that ran out first; else "health", i.e. damage) or
    ("timeout", None) while health is left. Lava ends the episode at once with health
    0 whatever the needs: the agent stood on it (its nearest lava at distance 0), which
    no other death does.

    ``ran_out``: the needs in the order they reached 0, where the caller knows it (a
    recording does); of the needs at 0 in ``z_end`` the first in it is named. Named in
    NEEDS order instead, food hid thirst: at Eat Plant's food review (runs/
    eat-plant-m12c, 4.4M frames) 141 of 256 deaths read food where drink was at 0 in
    187 of them."""
    if z_end.get("intrinsic:health", 1.0) > 0:
        return "timeout", None
    if nearest.get("closest:LAVA", UNSEEN_DISTANCE) <= 0:
        return "death", "lava"
    for need in (*ran_out, *NEEDS):
        if need in NEEDS and z_end.get(f"intrinsic:{need}", 1.0) <= 0:
            return "death", need
    return "death", "health"


def ran_out_order(z: np.ndarray, registry: FactorRegistry) -> tuple[str, ...]:
    """The needs at 0 by the last row of ``z`` (T, D: one execution's z, step by step),
    ordered by the step at which each last reached 0 and stayed there."""
    found = []
    for need in NEEDS:
        column = z[:, registry.index(f"intrinsic:{need}")]
        if column[-1] > 0:
            continue
        above = np.flatnonzero(column > 0)
        found.append((int(above[-1]) + 1 if above.size else 0, need))
    return tuple(need for _, need in sorted(found, key=lambda f: (f[0], NEEDS.index(f[1]))))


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
    asleep in the step that killed them, their mean length, needs at death and the
    share of them with each need at 0). From z_end alone, a death with several needs at
    0 names the first in NEEDS order (a recording knows which ran out first)."""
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
        # a death's cause names one need; several may be at 0 by then
        deaths["at_zero"] = {
            need: float((z_end[dead, names.index(f"intrinsic:{need}")] <= 0).mean())
            for need in NEEDS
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
