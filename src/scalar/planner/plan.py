"""``plan(kb, goal)``: the ordered (skill, n) steps for a goal, checked by simulation."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from scalar.planner.errors import PlanningError
from scalar.planner.goals import FactGoal, Goal, SkillGoal, parse_goal
from scalar.planner.operators import Operator, initial_state, is_resource
from scalar.planner.reach import Reachability, reachability
from scalar.planner.search import search
from scalar.planner.simulate import Simulation, simulate
from scalar.skills.schema import KnowledgeBase
from scalar.symbolic.registry import FactorRegistry, get_registry


@dataclass(frozen=True)
class PlanStep:
    """One step: run ``skill`` with count ``n`` (after any folded ephemeral skills)."""

    skill: str
    n: int
    layer: int
    """BFS layer of the skill; prerequisites always sit in lower layers."""
    requirements: Mapping[str, int]
    """What must hold before the step (ephemeral prerequisites merged in, if folded)."""
    consumption: Mapping[str, int]
    gain: Mapping[str, int]
    absorbed: tuple[tuple[str, int], ...] = ()
    """Ephemeral (skill, n) folded into this step, run first (Appendix D.2)."""


@dataclass(frozen=True)
class Plan:
    """A plan with its simulated states; ``states[i]`` is the state after ``steps[i]``."""

    env: str
    goal: Goal
    merge_ephemeral: bool
    initial: Mapping[str, int]
    steps: tuple[PlanStep, ...]
    states: tuple[Mapping[str, int], ...]
    gathered: Mapping[str, int]
    """Per countable resource: total collected or made over the plan."""
    consumed: Mapping[str, int]

    @property
    def prerequisites(self) -> tuple[PlanStep, ...]:
        """For a skill goal, the steps before the skill itself: the frontier's chain."""
        return self.steps[:-1] if isinstance(self.goal, SkillGoal) else self.steps

    @property
    def final_state(self) -> Mapping[str, int]:
        return self.states[-1] if self.states else self.initial


def _step(op: Operator, reach: Reachability) -> PlanStep:
    return PlanStep(
        skill=op.skill,
        n=op.n,
        layer=reach.skill_layer[op.skill],
        requirements=dict(op.requirements),
        consumption=dict(op.consumption),
        gain=dict(op.gain),
        absorbed=op.absorbed,
    )


def _check_goal(goal: Goal, steps: tuple[PlanStep, ...], final: Mapping[str, int]) -> None:
    if isinstance(goal, FactGoal) and final.get(goal.factor, 0) < goal.amount:
        raise PlanningError(f"internal: plan ends with {goal.factor} = {final.get(goal.factor, 0)}")
    if isinstance(goal, SkillGoal) and (not steps or steps[-1].skill != goal.skill):
        raise PlanningError(f"internal: plan does not end with {goal.skill!r}")


def plan(
    kb: KnowledgeBase,
    goal: Goal | str,
    *,
    merge_ephemeral: bool = False,
    registry: FactorRegistry | None = None,
    initial: Mapping[str, int] | None = None,
) -> Plan:
    """Plan ``goal`` with the KB's skills; every returned plan has passed simulation.

    ``goal`` is a FactGoal, a SkillGoal, or a string for :func:`parse_goal`.
    With ``merge_ephemeral`` each skill that needs an ephemeral gain (a table
    next to the agent) absorbs the ephemeral skill's requirements and
    consumption instead of relying on an earlier Place Table step (Appendix
    D.2); placements then do not carry over to later steps. Otherwise
    ephemeral skills are explicit steps and a placed block stays in the world.
    Raises PlanningError (InfeasibleGoalError, CycleError) when no plan exists.
    """
    registry = registry or get_registry(kb.env)
    if isinstance(goal, str):
        goal = parse_goal(goal, kb, registry)
    start = dict(initial_state(registry) if initial is None else initial)
    reach = reachability(kb.skills, registry, start)
    steps = tuple(_step(op, reach) for op in search(reach, goal, merge_ephemeral))
    result: Simulation = simulate(
        kb.skills,
        steps,
        registry,
        start,
        merge_ephemeral=merge_ephemeral,
        final_may_repeat=isinstance(goal, SkillGoal),
    )
    _check_goal(goal, steps, result.states[-1] if result.states else start)
    gathered = {k: v for k, v in result.gathered.items() if v > 0 and is_resource(registry, k)}
    consumed = {k: v for k, v in result.consumed.items() if v > 0 and is_resource(registry, k)}
    return Plan(
        env=registry.env_name,
        goal=goal,
        merge_ephemeral=merge_ephemeral,
        initial=start,
        steps=steps,
        states=result.states,
        gathered=gathered,
        consumed=consumed,
    )
