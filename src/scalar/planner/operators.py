"""Skills as integer operators at one count n, and how ephemeral skills fold in.

An :class:`Operator` is a skill evaluated at a concrete n: integer
requirements (ceil), consumption (ceil) and gains (floor), so that every
rounding is on the safe side. Applying it to a state s: check s >= requirements,
subtract consumption, then raise each gain key to at least its gain.

This module is pure Python: the planner never imports jax.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from scalar.skills.expressions import CountExpr
from scalar.skills.schema import SkillSpec
from scalar.symbolic.registry import INVENTORY_CAP, FactorRegistry

MAX_N = 99
"""Largest count parameter the planner will pass to a skill whose factor has no cap."""

State = dict[str, int]


@dataclass(frozen=True)
class Operator:
    """A skill (with any ephemeral skills folded into it) at one count n."""

    skill: str
    n: int
    requirements: Mapping[str, int]
    consumption: Mapping[str, int]
    gain: Mapping[str, int]
    absorbed: tuple[tuple[str, int], ...] = field(default=())
    """Ephemeral (skill, n) folded in ahead of ``skill``, in execution order (Appendix D.2)."""


def operator(spec: SkillSpec, n: int) -> Operator:
    """The skill at count n, rounded conservatively."""
    return Operator(
        skill=spec.skill_name,
        n=n,
        requirements=_positive({k: e.ceil(n) for k, e in spec.requirements.items()}),
        consumption=_positive({k: e.ceil(n) for k, e in spec.consumption.items()}),
        gain={k: g.expression.floor(n) for k, g in spec.gain.items()},
    )


def _positive(values: Mapping[str, int]) -> dict[str, int]:
    return {k: v for k, v in values.items() if v > 0}


def compose(parts: Sequence[Operator], drop: Iterable[str]) -> Operator:
    """One operator that runs ``parts`` in order; the last part is the skill itself.

    Before part i runs, the stock of k must cover its requirement plus what the
    earlier parts consumed: need[k] = max_i(req_i[k] + sum_{j<i} cons_j[k]).
    Keys in ``drop`` (ephemeral gains, e.g. a table next to the agent) are
    provided inside the composite: they are not required, and the folded
    parts' gains of them do not outlive it. The last part keeps all its gains.
    """
    dropped = set(drop)
    need: dict[str, int] = {}
    used: dict[str, int] = {}
    gain: dict[str, int] = {}
    for i, part in enumerate(parts):
        for key, amount in part.requirements.items():
            if key not in dropped:
                need[key] = max(need.get(key, 0), amount + used.get(key, 0))
        for key, amount in part.consumption.items():
            used[key] = used.get(key, 0) + amount
        for key, amount in part.gain.items():
            if key not in dropped or i == len(parts) - 1:
                gain[key] = max(gain.get(key, 0), amount)
    consumption = {k: v for k, v in used.items() if k not in dropped and v > 0}
    for key, amount in consumption.items():
        need[key] = max(need.get(key, 0), amount)
    main = parts[-1]
    absorbed = tuple((p.skill, p.n) for p in parts[:-1])
    return Operator(main.skill, main.n, need, consumption, gain, absorbed)


def cap_of(registry: FactorRegistry, key: str) -> int | None:
    return registry[key].cap if key in registry else None


def is_resource(registry: FactorRegistry, key: str) -> bool:
    """A countable inventory item (wood, arrows), as opposed to a tool or tier."""
    if key not in registry:
        return False
    factor = registry[key]
    return (
        factor.kind == "inventory"
        and not factor.binary
        and (factor.cap or INVENTORY_CAP) >= INVENTORY_CAP
    )


def max_gain(expr: CountExpr, cap: int | None) -> int | None:
    """Largest level a gain can promise for some n >= 1 without its target exceeding the cap.

    A termination target above the cap could never fire (the game clips the
    inventory), so such n are not allowed. None when even n = 1 is too much.
    """
    if expr.a == 0:
        return expr.floor(1) if cap is None or expr(1) <= cap else None
    if cap is None:
        return expr.floor(MAX_N)
    n_max = min(MAX_N, int((cap - expr.b) // expr.a)) if cap >= expr.b else 0
    return expr.floor(n_max) if n_max >= 1 else None


def choose_n(expr: CountExpr, level: int, cap: int | None) -> int | None:
    """Smallest n >= 1 whose gain reaches ``level`` with a target no higher than the cap."""
    n = 1
    if expr.a > 0 and level > expr.b:
        n = math.ceil((level - expr.b) / expr.a)
    if expr(n) < level or n > MAX_N or (cap is not None and expr(n) > cap):
        return None
    return n


INITIAL_INTRINSIC = 9
"""Health, food, drink, energy (and mana) all start at 9 in both games (world_gen.py)."""

CRAFTAX_INITIAL = {
    "level:monsters_killed_0": 10,  # craftax/world_gen/world_gen.py:665-667 "First ladder starts open"
    "attribute:dexterity": 1,
    "attribute:strength": 1,
    "attribute:intelligence": 1,
}


def initial_state(registry: FactorRegistry) -> State:
    """The symbolic state at reset: empty inventory, full intrinsics, open first ladder."""
    state = {f.name: INITIAL_INTRINSIC for f in registry.of_kind("intrinsic")}
    if registry.env_name == "craftax":
        state.update({k: v for k, v in CRAFTAX_INITIAL.items() if k in registry})
    return state
