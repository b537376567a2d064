"""Skill validation (paper section 3.1) and the graph checks of ``scalar kb validate``.

Feasibility: a skill is kept when its requirements are reachable from the
initial state through skills already kept. Novelty: it is kept only if it
gains something (a key, or a higher level of one) that the kept skills do not
already provide. Skills are considered in BFS layers, and in KB order within a
layer, so the first skill to provide a fact keeps it. Every discarded skill
carries its reason.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from scalar.planner.errors import GoalError, PlanningError
from scalar.planner.goals import SkillGoal, parse_goal
from scalar.planner.operators import cap_of, initial_state, max_gain
from scalar.planner.plan import plan
from scalar.planner.reach import (
    Reachability,
    blocked_cycles,
    cycle_message,
    explain,
    reachability,
)
from scalar.skills.kb import Problem
from scalar.skills.schema import KnowledgeBase, SkillSpec
from scalar.symbolic.registry import FactorRegistry, get_registry


@dataclass(frozen=True)
class Discarded:
    skill: str
    reason: str


@dataclass(frozen=True)
class SkillValidation:
    """Outcome of feasibility and novelty filtering, in acceptance order."""

    accepted: tuple[str, ...]
    discarded: tuple[Discarded, ...]
    layers: Mapping[str, int]


def _best_gains(spec: SkillSpec, registry: FactorRegistry) -> dict[str, int]:
    out = {}
    for key, gain in spec.gain.items():
        best = max_gain(gain.expression, cap_of(registry, key))
        if best is not None:
            out[key] = best
    return out


def validate_skills(
    kb: KnowledgeBase,
    registry: FactorRegistry | None = None,
    initial: Mapping[str, int] | None = None,
) -> SkillValidation:
    """Keep feasible, novel skills; discard the rest with a reason each."""
    registry = registry or get_registry(kb.env)
    levels = dict(initial_state(registry) if initial is None else initial)
    start = dict(levels)
    provider: dict[str, str] = {}
    accepted: list[str] = []
    layers: dict[str, int] = {}
    discarded: list[Discarded] = []
    pending = list(kb.skills)
    layer = 0
    while pending:
        layer += 1
        frozen = dict(levels)
        ready = [
            s
            for s in pending
            if all(frozen.get(k, 0) >= e.ceil(1) for k, e in s.requirements.items())
        ]
        if not ready:
            break
        for spec in ready:
            pending.remove(spec)
            new = {k: v for k, v in _best_gains(spec, registry).items() if v > levels.get(k, 0)}
            if not new:
                discarded.append(Discarded(spec.skill_name, _not_novel(spec, provider, start)))
                continue
            accepted.append(spec.skill_name)
            layers[spec.skill_name] = layer
            for key, value in new.items():
                levels[key] = value
                provider[key] = spec.skill_name
    reach = reachability(kb.skills, registry, start)
    for spec in pending:
        discarded.append(Discarded(spec.skill_name, _infeasible(spec, reach)))
    return SkillValidation(tuple(accepted), tuple(discarded), layers)


def _not_novel(spec: SkillSpec, provider: Mapping[str, str], start: Mapping[str, int]) -> str:
    sources = sorted(
        {provider.get(k, "the initial state" if k in start else "?") for k in spec.gain}
    )
    return f"not novel: everything it gains is already achievable (via {', '.join(sources)})"


def _infeasible(spec: SkillSpec, reach: Reachability) -> str:
    reasons = []
    for key, expr in spec.requirements.items():
        level = expr.ceil(1)
        if reach.level(key) < level:
            reasons.append(
                f"{key} >= {level} is unreachable ({explain(reach, key, level).message})"
            )
    return "infeasible: " + "; ".join(reasons)


def graph_problems(
    kb: KnowledgeBase,
    registry: FactorRegistry | None = None,
    extra_goals: Sequence[str] = (),
    positions: Mapping[str, int] | None = None,
    unparsed: Sequence[str] = (),
    max_skills: int | None = None,
) -> list[Problem]:
    """Cycles, skills that can never run, redundant skills and unreachable goals.

    ``positions`` maps a skill to its index in the file (``kb`` may hold only the
    skills that parsed, so its own order is not the file's); ``unparsed`` names the
    skills left out. A skill that cannot run only because the skills it needs cannot
    run is not an error of its own: those are listed once, after their causes.
    ``max_skills`` is K_max, the experts a run allocates."""
    registry = registry or get_registry(kb.env)
    reach = reachability(kb.skills, registry, initial_state(registry))
    index = dict(positions) if positions is not None else {}
    for i, s in enumerate(kb.skills):
        index.setdefault(s.skill_name, i)
    cycles = blocked_cycles(reach)
    problems = [Problem("skills", cycle_message(reach, cycle)) for cycle in cycles]
    if max_skills is not None and len(kb.skills) + len(unparsed) > max_skills:
        count = len(kb.skills) + len(unparsed)
        message = (
            f"{count} skills, more than K_max = {max_skills} (the experts a run allocates, "
            "--max-skills); raise it or split the KB"
        )
        problems.append(Problem("skills", message))
    in_cycle = {name for cycle in cycles for name in cycle}
    blocked = [
        s
        for s in kb.skills
        if s.skill_name not in reach.skill_layer and s.skill_name not in in_cycle
    ]
    gains_of_blocked = {key for s in blocked for key in s.gain}
    left_out = (
        f"; left out because they did not parse: {', '.join(repr(n) for n in unparsed)}"
        if unparsed
        else ""
    )
    needs: dict[str, list[tuple[str, int]]] = {}  # a missing key -> (skill, level) needing it
    missing_of: dict[str, list[str]] = {}
    for spec in blocked:
        missing_of[spec.skill_name] = []
        for key, expr in spec.requirements.items():
            level = expr.ceil(1)
            if key in registry and reach.level(key) < level:  # unknown keys: load's
                missing_of[spec.skill_name].append(key)
                needs.setdefault(key, []).append((spec.skill_name, level))
    reported = set()
    for key, needers in needs.items():
        if key in gains_of_blocked:
            continue  # a skill gains it but cannot run itself: a consequence
        name, level = needers[0]
        why = explain(reach, key, level).message
        others = [n for n, _ in needers[1:]]
        also = f"; also needed by {', '.join(repr(n) for n in others)}" if others else ""
        message = f"can never run: {key} >= {level} is unreachable ({why}{left_out}){also}"
        path = f"skills[{index[name]}].requirements.{key}"
        problems.append(Problem(path, message, skill=name))
        reported.update(n for n, _ in needers)
    consequences = [s.skill_name for s in blocked if s.skill_name not in reported]
    if consequences:
        names = ", ".join(repr(n) for n in consequences)
        message = f"{len(consequences)} more skills can never run because of the above: {names}"
        problems.append(Problem("skills", message))
    for item in validate_skills(kb, registry).discarded:
        if item.reason.startswith("not novel"):
            problems.append(
                Problem(f"skills[{index[item.skill]}]", item.reason, "warning", item.skill)
            )
    goals = [(f"goals[{i}]", g) for i, g in enumerate(kb.goals)]
    goals += [(f"--goal {g!r}", g) for g in extra_goals]
    for where, text in goals:
        problems.extend(_goal_problems(kb, registry, where, text))
    return problems


def _goal_problems(
    kb: KnowledgeBase, registry: FactorRegistry, where: str, text: str
) -> list[Problem]:
    try:
        goal = parse_goal(text, kb, registry)
    except GoalError as error:
        return [Problem(where, str(error))]
    try:
        plan(kb, goal, registry=registry)
    except PlanningError as error:
        target = f"skill {goal.skill!r}" if isinstance(goal, SkillGoal) else f"goal {text!r}"
        return [Problem(where, f"{target} is unreachable: {error}")]
    return []
