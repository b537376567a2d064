"""Resource-aware backward chaining: goal regression over counts.

The search keeps ``need``, the facts that must hold before the steps planned so
far (which run after it). It repeatedly takes the unmet fact with the highest
BFS layer, picks the best producer of it, and prepends that skill at the
smallest n that reaches the level. Prepending operator o to need gives

    need'[k] = max(req_o[k], cons_o[k] + (0 if gain_o[k] >= need[k] else need[k]))

so consumption made by later steps is collected up front: Make Stone Pickaxe
plans to Get Wood(k) -> Place Table -> Make Wood Pickaxe -> Get Stone(m) with k
and m the least amounts that work. Taking the highest layer first puts every
prerequisite in an earlier layer; a tool, once made, is never needed again
below its layer, so it is never made twice. When an earlier need would exceed
the inventory cap, the collection is split: a second gathering step is placed
right after the consumer, and :mod:`scalar.planner.frontload` then fills the
first one to the cap (Get Wood(9) -> ... -> Get Wood(k)).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from scalar.planner.errors import CycleError, InfeasibleGoalError, PlanningError
from scalar.planner.frontload import front_load, prune_redundant, restore_late
from scalar.planner.goals import FactGoal, Goal, SkillGoal
from scalar.planner.operators import Operator, cap_of, choose_n, compose, operator
from scalar.planner.reach import Reachability, explain
from scalar.planner.simulate import ephemeral_keys
from scalar.skills.schema import SkillSpec

MAX_STEPS = 400
"""A plan longer than this is reported as an error rather than searched further."""


def regress(op: Operator, need: Mapping[str, int]) -> dict[str, int]:
    """What must hold before ``op`` so that ``need`` holds after it."""
    keys = set(need) | set(op.requirements) | set(op.consumption)
    before = {}
    for key in keys:
        after = need.get(key, 0)
        if key in op.gain and op.gain[key] >= after:
            after = 0
        value = max(op.requirements.get(key, 0), op.consumption.get(key, 0) + after)
        if value > 0:
            before[key] = value
    return before


def infeasible(reach: Reachability, key: str, level: int, context: str = "") -> InfeasibleGoalError:
    """The error for an unreachable fact: a CycleError when skills need each other."""
    blocker = explain(reach, key, level)
    prefix = f"{context}: " if context else ""
    message = f"{prefix}cannot reach {key} >= {level}: {blocker.message}"
    if blocker.cycle:
        return CycleError(message, blocker.cycle)
    return InfeasibleGoalError(message, blocker.missing)


@dataclass
class Search:
    """One backward search; ``steps`` collects operators last-first."""

    reach: Reachability
    merge_ephemeral: bool
    steps: list[Operator] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.index = {s.skill_name: i for i, s in enumerate(self.reach.skills)}
        self.transient = ephemeral_keys(self.reach.skills) if self.merge_ephemeral else frozenset()

    def cap(self, key: str) -> int | None:
        return cap_of(self.reach.registry, key)

    def producer(self, key: str, level: int) -> tuple[SkillSpec, int]:
        """Best runnable skill for ``key >= level`` and the n to run it at."""
        for spec in self.reach.producers(key, level):
            n = choose_n(spec.gain[key].expression, level, self.cap(key))
            if n is not None:
                return spec, n
        raise infeasible(self.reach, key, level)

    def operator_for(self, spec: SkillSpec, n: int) -> Operator:
        """The skill at n; in merge mode with its ephemeral prerequisites folded in (D.2)."""
        if not self.merge_ephemeral:
            return operator(spec, n)
        parts: list[Operator] = []
        self._fold(spec, n, parts, [spec.skill_name])
        return compose([*parts, operator(spec, n)], self.transient)

    def _fold(self, spec: SkillSpec, n: int, parts: list[Operator], path: list[str]) -> None:
        for key, expr in spec.requirements.items():
            if key not in self.transient:
                continue
            producer, pn = self.producer(key, expr.ceil(n))
            if producer.skill_name in path:
                chain = " -> ".join([*path, producer.skill_name])
                raise CycleError(f"ephemeral skills need each other: {chain}", (*path,))
            if all(p.skill != producer.skill_name for p in parts):
                self._fold(producer, pn, parts, [*path, producer.skill_name])
                parts.append(operator(producer, pn))

    def prepend(self, op: Operator, need: dict[str, int]) -> dict[str, int]:
        """Put ``op`` before the planned steps, splitting collection at the cap first."""
        for key, used in op.consumption.items():
            cap = self.cap(key)
            after = 0 if op.gain.get(key, -1) >= need.get(key, 0) else need.get(key, 0)
            if (
                cap is not None
                and after > 0
                and max(op.requirements.get(key, 0), used + after) > cap
            ):
                need = self.achieve(key, need)  # runs right after op
        for key, amount in {**op.requirements, **op.consumption}.items():
            if (cap := self.cap(key)) is not None and amount > cap:
                raise PlanningError(
                    f"{op.skill}({op.n}) needs {key} >= {amount} at once, above the cap {cap}"
                )
        self.steps.append(op)
        if len(self.steps) > MAX_STEPS:
            raise PlanningError(
                f"plan grew beyond {MAX_STEPS} steps; the KB's counts do not converge"
            )
        return regress(op, need)

    def achieve(self, key: str, need: dict[str, int]) -> dict[str, int]:
        """Prepend the producer of ``key >= need[key]``."""
        spec, n = self.producer(key, need[key])
        op = self.operator_for(spec, n)
        if op.gain.get(key, 0) < need[key]:  # would loop without progress
            raise PlanningError(
                f"internal: {spec.skill_name}({n}) does not raise {key} to {need[key]}"
            )
        return self.prepend(op, need)

    def priority(self, key: str, level: int) -> tuple[int, int]:
        layer = self.reach.layer(key, level)
        if layer is None:
            raise infeasible(self.reach, key, level)
        best = self.reach.producers(key, level)
        return layer, self.index[best[0].skill_name] if best else -1

    def close(self, need: dict[str, int]) -> None:
        """Regress until the initial state satisfies ``need``."""
        initial = self.reach.initial
        while unmet := [k for k, v in need.items() if initial.get(k, 0) < v]:
            key = max(unmet, key=lambda k: self.priority(k, need[k]))
            need = self.achieve(key, need)


def search(reach: Reachability, goal: Goal, merge_ephemeral: bool) -> list[Operator]:
    """The operators of a plan for ``goal``, first to last (not yet simulated)."""
    run = Search(reach, merge_ephemeral)
    if isinstance(goal, SkillGoal):
        spec = next((s for s in reach.skills if s.skill_name == goal.skill), None)
        if spec is None:
            raise PlanningError(f"no skill named {goal.skill!r}")
        if spec.skill_name not in reach.skill_layer:
            key, level = next(
                (k, e.ceil(1)) for k, e in spec.requirements.items() if reach.level(k) < e.ceil(1)
            )
            raise infeasible(reach, key, level, context=f"{spec.skill_name!r} can never run")
        run.close(run.prepend(run.operator_for(spec, goal.n), {}))
    else:
        assert isinstance(goal, FactGoal)
        if reach.layer(goal.factor, goal.amount) is None:
            raise infeasible(reach, goal.factor, goal.amount)
        run.close({goal.factor: goal.amount})
    steps = prune_redundant(run.steps[::-1], reach.initial, run.cap, isinstance(goal, SkillGoal))
    steps = front_load(steps, reach.skills, reach.initial, run.cap)
    registry = reach.registry
    return restore_late(
        steps,
        reach.initial,
        run.cap,
        lambda key: key in registry and registry[key].kind == "intrinsic",
    )
