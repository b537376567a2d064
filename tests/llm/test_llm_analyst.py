"""The LLM analyst: scripted answers go through apply_rules; bad output never crashes."""

from __future__ import annotations

import json

import pytest

from scalar.analysis.revision import Evidence
from scalar.analysis.trajectory import Change, Execution
from scalar.llm.client import LLMClient
from scalar.llm.fake import ScriptedProvider
from scalar.llm.llm_analyst import LLMAnalyst
from scalar.skills.expressions import CountExpr
from scalar.skills.kb import load_bundled_kb
from scalar.skills.schema import SURVIVAL_DISCOUNT, SURVIVAL_SHAPING, reward_of
from scalar.symbolic.registry import get_registry

REGISTRY = get_registry("classic")


@pytest.fixture(scope="module")
def kb():
    return load_bundled_kb("classic")


def analyst_for(*replies: str) -> tuple[LLMAnalyst, ScriptedProvider]:
    provider = ScriptedProvider(list(replies))
    return LLMAnalyst(LLMClient(provider, sleep=lambda _: None), REGISTRY), provider


def table_run(wood: float = 4) -> Execution:
    """Place Table succeeding with one wood used (the bundled KB says four)."""
    return Execution(
        skill="Place Table",
        n=1,
        outcome="success",
        z_start={"wood": wood, "intrinsic:health": 9},
        z_end={"wood": wood - 1, "achievement:PLACE_TABLE": 1, "intrinsic:health": 9},
        changes=(Change(3, "PLACE_TABLE", {"wood": -1, "achievement:PLACE_TABLE": 1}),),
        action_counts={"LEFT": 2, "PLACE_TABLE": 1},
        length=4,
    )


def stone_run() -> Execution:
    return Execution(
        skill="Collect Stone",
        n=2,
        outcome="success",
        z_start={"wood_pickaxe": 1},
        z_end={"wood_pickaxe": 1, "stone": 2},
        changes=(Change(5, "DO", {"stone": 1}), Change(9, "DO", {"stone": 1})),
        action_counts={"DO": 2, "UP": 8},
        length=10,
    )


def success(skill: str, *runs: Execution, n: int = 1) -> Evidence:
    return Evidence(kind="success", skill=skill, n=n, executions=runs, success_rate=0.1)


def answer(skill: str, **fields) -> str:
    return json.dumps({"skill_name": skill, **fields})


def test_lowering_an_overestimated_consumption_is_applied(kb) -> None:
    spec = kb.skill("Place Table")
    reply = answer(
        "Place Table",
        updated_requirements={"wood": "lambda n: 1"},
        updated_consumption={"wood": "lambda n: 1"},
        updated_gain={},
    )
    analyst, provider = analyst_for("I compared the runs.\n```json\n" + reply + "\n```")
    revision = analyst.review(spec, kb, success("Place Table", table_run(), table_run(5)))
    assert revision is not None and analyst.last_error is None
    assert revision.spec.requirements["wood"] == CountExpr.constant(1)
    assert revision.spec.consumption["wood"] == CountExpr.constant(1)
    assert revision.spec.termination == spec.termination  # only the counts changed
    assert revision.analyst == "llm"
    assert "requirements: wood lambda n: 4 -> lambda n: 1" in revision.reasons
    assert revision.details["template"] == "analysis_success.v1"
    assert revision.details["answer"]["updated_consumption"] == {"wood": "lambda n: 1"}
    prompt = provider.requests[0].messages[0].content
    assert "ACTION SUMMARY" in prompt and "t=3 action=PLACE_TABLE" in prompt
    others = prompt.split("## The other skills", 1)[1].split("## Successful runs", 1)[0]
    assert "Make Wood Pickaxe" in others and '"termination"' not in others
    assert '"skill_name": "Place Table"' not in others


def test_dropping_a_tool_without_proof_is_refused(kb) -> None:
    spec = kb.skill("Collect Stone")
    reply = answer(
        "Collect Stone",
        updated_requirements={},
        updated_consumption={},
        updated_gain={
            "stone": {"type": "inventory", "expression": "lambda n: n"},
            "iron": "lambda n: 1",
        },
    )
    analyst, _ = analyst_for(reply)
    assert analyst.review(spec, kb, success("Collect Stone", stone_run(), n=2)) is None
    notes = analyst.last_details["notes"]
    assert any("kept 'wood_pickaxe'" in note for note in notes)
    assert any("refused gain 'iron'" in note for note in notes)
    assert analyst.last_error is None


def test_garbage_output_returns_none_with_the_reason(kb) -> None:
    analyst, provider = analyst_for("no idea", "[1, 2", answer("Place Table", updated_gain=5))
    assert analyst.review(kb.skill("Place Table"), kb, success("Place Table", table_run())) is None
    assert "OutputInvalid" in analyst.last_error and len(provider.requests) == 3


def test_an_answer_about_another_skill_is_repaired(kb) -> None:
    wrong = answer("Collect Wood", updated_consumption={"wood": "lambda n: 1"})
    right = answer(
        "Place Table",
        updated_requirements={"wood": "lambda n: 2"},
        updated_consumption={"wood": "lambda n: 2"},
    )
    analyst, provider = analyst_for(wrong, right)
    revision = analyst.review(kb.skill("Place Table"), kb, success("Place Table", table_run()))
    assert revision is not None and revision.spec.consumption["wood"] == CountExpr.constant(2)
    assert "skill_name must be 'Place Table'" in provider.requests[1].messages[-1].content


def test_offline_miss_never_crashes(kb) -> None:
    analyst = LLMAnalyst(LLMClient(ScriptedProvider(), offline=True), REGISTRY)
    assert analyst.review(kb.skill("Place Table"), kb, success("Place Table", table_run())) is None
    assert "OfflineMiss" in analyst.last_error


def test_failure_analysis_adds_known_prerequisites_only(kb) -> None:
    spec = kb.skill("Defeat Zombie")
    died = Execution(
        skill="Defeat Zombie",
        n=1,
        outcome="death",
        z_start={"wood_sword": 1},
        z_end={"wood_sword": 1, "intrinsic:health": 0},
        changes=(Change(7, "DO", {"intrinsic:health": -9}),),
        action_counts={"DO": 7},
        length=8,
        death_cause="health",
    )
    reply = answer(
        "Defeat Zombie",
        failure_analysis="The zombie wins fights with a wood sword.",
        suggested_prerequisites=["stone_sword", "intrinsic:health"],
        updated_requirements={"wood_sword": "lambda n: 0"},
    )
    analyst, provider = analyst_for(reply)
    evidence = Evidence(kind="failure", skill="Defeat Zombie", n=1, executions=(died,))
    revision = analyst.review(spec, kb, evidence)
    assert revision is not None
    assert revision.spec.requirements["stone_sword"] == CountExpr.constant(1)
    assert revision.spec.requirements["wood_sword"] == CountExpr.constant(1)  # kept
    assert "intrinsic:health" not in revision.spec.requirements  # no skill gains it
    assert revision.reasons[0].startswith("failure analysis: The zombie")
    notes = revision.details["notes"]
    assert any("refused requirement 'intrinsic:health'" in note for note in notes)
    assert revision.details["template"] == "analysis_failure.v5"
    prompt = provider.requests[0].messages[0].content
    assert "success rate 0.0%" in prompt and "stone_sword" in prompt
    assert "Dominant failure: death (health) in 100% of 1 failed executions." in prompt


def test_failure_prompt_names_the_skills_that_restore_a_need(kb) -> None:
    """Item 5: the LLM analyst gets the same survival evidence as the symbolic one, and
    the paper's instruction not to answer it with a once-per-episode achievement."""
    starved = Execution(
        skill="Eat Plant",
        n=1,
        outcome="death",
        z_start={"achievement:PLACE_PLANT": 1},
        z_end={"intrinsic:food": 0, "intrinsic:health": 0},
        changes=(Change(300, "NOOP", {"intrinsic:food": -1}),),
        action_counts={"NOOP": 300},
        length=301,
        death_cause="food",
    )
    analyst, provider = analyst_for(answer("Eat Plant", failure_analysis="It starved."))
    evidence = Evidence(kind="failure", skill="Eat Plant", n=1, executions=(starved,) * 2)
    analyst.review(kb.skill("Eat Plant"), kb, evidence)
    prompt = provider.requests[0].messages[0].content
    assert "Dominant failure: death (food) in 100% of 2 failed executions." in prompt
    restorers = [s.skill_name for s in kb.skills if "intrinsic:food" in s.gain]
    assert restorers, "the test KB has a skill that restores food"
    assert "Skills that restore food:" in prompt
    # the paper's rule: those skills' achievements fire once per episode, so the LLM is
    # told not to add one against dying of a need
    assert "fire once per episode, so the skill must learn to repeat them" in prompt
    assert "do not add the achievement of a skill" in prompt


@pytest.mark.parametrize("learn", [True, False])
def test_an_llm_answer_to_death_by_a_need_shapes_the_reward(kb, learn) -> None:
    """``learn_survival`` in a failure answer sets reward.survival for the need the
    deaths point to, as the symbolic analyst does, and adds no prerequisite; without it
    the spec stays as it was."""
    thirsty = Execution(
        skill="Eat Plant",
        n=1,
        outcome="death",
        z_start={"achievement:PLACE_PLANT": 1},
        z_end={"intrinsic:drink": 0, "intrinsic:health": 0},
        changes=(Change(200, "NOOP", {"intrinsic:drink": -1}),),
        action_counts={"NOOP": 200},
        length=201,
        death_cause="drink",
    )
    reply = answer("Eat Plant", failure_analysis="It died of thirst.", learn_survival=learn)
    analyst, provider = analyst_for(reply)
    spec = kb.skill("Eat Plant")
    evidence = Evidence(kind="failure", skill="Eat Plant", n=1, executions=(thirsty,) * 2)
    revision = analyst.review(spec, kb, evidence)
    assert '"learn_survival": false' in provider.requests[0].messages[0].content
    if not learn:
        assert revision is None
        return
    assert revision is not None and revision.spec.requirements == spec.requirements
    assert reward_of(revision.spec).survival == SURVIVAL_SHAPING
    # the need comes from the recorded deaths, as the symbolic analyst has it
    assert reward_of(revision.spec).survival_needs == ("drink",)
    assert f"reward.survival 0 -> {SURVIVAL_SHAPING:g} drink" in revision.reasons
    assert reward_of(revision.spec).discount == SURVIVAL_DISCOUNT  # the wait's horizon
    assert f"reward.discount run's -> {SURVIVAL_DISCOUNT:g}" in revision.reasons


def test_an_exhausted_llm_review_pays_for_every_need_the_failures_ended_without(kb) -> None:
    """With ``survival_needs="exhausted"`` the LLM's ``learn_survival`` answer is applied
    as the symbolic analyst applies it: drink (what the agents died of) and food, at 0
    at the end of both failures; energy, left, is not paid for."""
    dry = Execution(
        skill="Eat Plant",
        n=1,
        outcome="death",
        z_start={"achievement:PLACE_PLANT": 1},
        z_end={"intrinsic:drink": 0, "intrinsic:food": 0, "intrinsic:energy": 3},
        changes=(
            Change(180, "NOOP", {"intrinsic:drink": -1}),
            Change(190, "NOOP", {"intrinsic:food": -1}),
        ),
        action_counts={"NOOP": 200},
        length=201,
        death_cause="drink",
    )
    reply = answer("Eat Plant", failure_analysis="Thirst and hunger.", learn_survival=True)
    provider = ScriptedProvider([reply])
    client = LLMClient(provider, sleep=lambda _: None)
    analyst = LLMAnalyst(client, REGISTRY, survival_needs="exhausted")
    evidence = Evidence(kind="failure", skill="Eat Plant", n=1, executions=(dry,) * 2)
    revision = analyst.review(kb.skill("Eat Plant"), kb, evidence)
    assert revision is not None
    assert reward_of(revision.spec).weighed_needs() == ("food", "drink")
    with pytest.raises(ValueError, match="survival_needs must be one of"):
        LLMAnalyst(client, REGISTRY, survival_needs="all")
