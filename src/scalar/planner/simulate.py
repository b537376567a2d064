"""Run a plan symbolically, straight from the skill specs, and check every step.

This is the planner's independent referee: it re-reads each skill's
requirements, consumption and gain at the step's n (it does not trust the
planner's composed operators), runs folded ephemeral skills one by one, and
raises :class:`SimulationError` on an unmet requirement, a negative count, a
gain target above the inventory cap, or (optionally) a step that changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from scalar.planner.errors import SimulationError
from scalar.planner.operators import cap_of
from scalar.skills.schema import SkillSpec
from scalar.symbolic.registry import FactorRegistry


class StepLike(Protocol):
    skill: str
    n: int
    absorbed: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class Simulation:
    """States after each step, and the totals moved."""

    states: tuple[Mapping[str, int], ...]
    gathered: Mapping[str, int]
    """Total raised by gains, per key (what was collected or made)."""
    consumed: Mapping[str, int]


def ephemeral_keys(skills: Iterable[SkillSpec]) -> frozenset[str]:
    """Keys only ephemeral skills gain: placements that hold only next to the agent."""
    skills = list(skills)
    placed = {k for s in skills if s.ephemeral for k in s.gain}
    durable = {k for s in skills if not s.ephemeral for k in s.gain}
    return frozenset(placed - durable)


class _Run:
    def __init__(
        self, specs: Mapping[str, SkillSpec], registry: FactorRegistry, state: dict
    ) -> None:
        self.specs, self.registry, self.state = specs, registry, state
        self.gathered: dict[str, int] = {}
        self.consumed: dict[str, int] = {}

    def part(self, where: str, name: str, n: int) -> None:
        spec = self.specs.get(name)
        if spec is None:
            raise SimulationError(f"{where}: no skill named {name!r}")
        if n < 1:
            raise SimulationError(f"{where}: count n must be at least 1, got {n}")
        for key, expr in spec.requirements.items():
            need, have = expr.ceil(n), self.state.get(key, 0)
            if have < need:
                raise SimulationError(f"{where}: {name} needs {key} >= {need} but has {have}")
        for key, expr in spec.consumption.items():
            left = self.state.get(key, 0) - expr.ceil(n)
            if left < 0:
                raise SimulationError(f"{where}: {name} would leave {key} at {left}")
            self.state[key] = left
            self.consumed[key] = self.consumed.get(key, 0) + expr.ceil(n)
        for key, gain in spec.gain.items():
            target, cap = gain.expression(n), cap_of(self.registry, key)
            if cap is not None and target > cap:
                raise SimulationError(
                    f"{where}: {name} targets {key} >= {target}, above the cap {cap}"
                )
            new = max(self.state.get(key, 0), math.floor(target))
            self.gathered[key] = self.gathered.get(key, 0) + new - self.state.get(key, 0)
            self.state[key] = new


def _label(step: StepLike) -> str:
    folded = "".join(f" + {name}" for name, _ in step.absorbed)
    return f"{step.skill}({step.n}){folded}"


def _changes_nothing(spec: SkillSpec, n: int, before: Mapping[str, int]) -> bool:
    return all(before.get(k, 0) >= g.expression.floor(n) for k, g in spec.gain.items())


def simulate(
    skills: Sequence[SkillSpec],
    steps: Sequence[StepLike],
    registry: FactorRegistry,
    initial: Mapping[str, int],
    *,
    merge_ephemeral: bool = False,
    forbid_redundant: bool = True,
    final_may_repeat: bool = False,
) -> Simulation:
    """Run ``steps`` from ``initial``; raise SimulationError at the first broken step.

    With ``merge_ephemeral`` the placements folded into a step do not outlive
    it (Appendix D.2); otherwise a placed block stays in the world. With
    ``forbid_redundant`` a step whose gains are all held already is an error
    (a tool made twice), except the last one when ``final_may_repeat``.
    """
    specs = {s.skill_name: s for s in skills}
    transient = ephemeral_keys(skills) if merge_ephemeral else frozenset()
    run = _Run(specs, registry, dict(initial))
    states = []
    for i, step in enumerate(steps):
        where = f"step {i + 1} {_label(step)}"
        before = dict(run.state)
        main = specs.get(step.skill)
        check = forbid_redundant and not (final_may_repeat and i == len(steps) - 1)
        if check and main is not None and _changes_nothing(main, step.n, before):
            raise SimulationError(f"{where}: changes nothing; its gains are already held")
        for name, n in step.absorbed:
            run.part(where, name, n)
        run.part(where, step.skill, step.n)
        own = main.gain if main is not None else {}
        for key in transient - set(own):  # folded placements are gone once the step is done
            run.state[key] = before.get(key, 0)
        states.append(dict(run.state))
    return Simulation(tuple(states), dict(run.gathered), dict(run.consumed))
