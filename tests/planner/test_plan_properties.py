"""Property tests: random feasible KBs always plan to valid, capped plans; broken KBs fail fast."""

from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plan_kbgen import TOOLS, feasible_kbs, goals_for, heavy_chains

from scalar.planner import (
    CycleError,
    FactGoal,
    InfeasibleGoalError,
    SkillGoal,
    initial_state,
    plan,
    simulate,
)
from scalar.skills.expressions import CountExpr
from scalar.skills.schema import KnowledgeBase
from scalar.symbolic.registry import get_registry

REGISTRY = get_registry("classic")


@pytest.mark.parametrize("merge", [False, True], ids=["explicit", "merge"])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_random_feasible_kbs_plan_to_their_goal(merge: bool, data) -> None:
    kb = data.draw(feasible_kbs())
    goal = data.draw(goals_for(kb))
    started = time.perf_counter()
    result = plan(kb, goal, merge_ephemeral=merge)
    assert time.perf_counter() - started < 2.0
    # An independent re-run of the steps from the specs.
    run = simulate(
        kb.skills,
        result.steps,
        REGISTRY,
        initial_state(REGISTRY),
        merge_ephemeral=merge,
        final_may_repeat=isinstance(goal, SkillGoal),
    )
    assert tuple(run.states) == result.states
    for state in result.states:
        for key, value in state.items():
            assert value >= 0, (key, value)
            cap = REGISTRY[key].cap
            assert cap is None or value <= cap, (key, value)
    final = result.final_state
    if isinstance(goal, FactGoal):
        assert final.get(goal.factor, 0) >= goal.amount
    else:
        assert result.steps[-1].skill == goal.skill and result.steps[-1].n == goal.n
    for tool in TOOLS:  # a tool is made at most once
        assert sum(1 for s in result.steps if s.gain.get(tool, 0) > 0) <= 1
    if merge:
        assert not any(kb.skill(s.skill).ephemeral for s in result.steps[:-1])


@settings(max_examples=40, deadline=None)
@given(kb=heavy_chains(), merge=st.booleans())
def test_collection_is_split_at_the_cap(kb: KnowledgeBase, merge: bool) -> None:
    last = kb.skills[-1]
    result = plan(kb, FactGoal(last.primary_gain, 1), merge_ephemeral=merge)
    for resource, gatherer in (("wood", "Get Wood"), ("stone", "Get Stone")):
        used = sum(s.consumption.get(resource, 0) for s in result.steps)
        assert result.gathered.get(resource, 0) == used  # nothing collected in vain
        gathers = [s.n for s in result.steps if s.skill == gatherer]
        assert all(n <= 9 for n in gathers)
        if used > 9:
            assert len(gathers) >= 2 and gathers[0] == 9
    assert max(state.get("wood", 0) for state in result.states) <= 9


def _requirers(kb: KnowledgeBase, key: str) -> list[str]:
    return [s.skill_name for s in kb.skills if key in s.requirements]


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_removing_a_producer_names_the_missing_factor(data) -> None:
    kb = data.draw(feasible_kbs())
    needed = [k for s in kb.skills for k in s.requirements]
    if not needed:
        return
    key = data.draw(st.sampled_from(needed))
    user = data.draw(st.sampled_from(_requirers(kb, key)))
    broken = kb.with_skills(
        [s.skill_name for s in kb.skills if key not in s.gain or s.skill_name == user]
    )
    if key in broken.skill(user).gain:  # the user also produced the key itself
        return
    with pytest.raises(InfeasibleGoalError) as info:
        plan(broken, SkillGoal(user))
    assert key in info.value.missing or isinstance(info.value, CycleError)
    assert key in str(info.value) or "cycle" in str(info.value)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_cycles_are_reported_quickly(data) -> None:
    kb = data.draw(feasible_kbs())
    pairs = [
        (a, b)
        for a in kb.skills
        for b in kb.skills
        if a is not b
        and a.primary_gain in b.requirements
        and not a.requirements.get(b.primary_gain)
        and sum(1 for s in kb.skills if a.primary_gain in s.gain) == 1
        and sum(1 for s in kb.skills if b.primary_gain in s.gain) == 1
    ]
    if not pairs:
        return
    a, b = data.draw(st.sampled_from(pairs))
    looped = a.model_copy(
        update={"requirements": {**a.requirements, b.primary_gain: CountExpr.constant(1)}}
    )
    kb = kb.model_copy(update={"skills": tuple(looped if s is a else s for s in kb.skills)})
    started = time.perf_counter()
    with pytest.raises(CycleError) as info:
        plan(kb, SkillGoal(b.skill_name))
    assert time.perf_counter() - started < 2.0
    assert {a.skill_name, b.skill_name} <= set(info.value.cycle) or a.skill_name in info.value.cycle
    assert "cycle" in str(info.value)
