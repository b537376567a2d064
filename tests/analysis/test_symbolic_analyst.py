"""The symbolic analyst and the revision rules, on hand-built executions."""

from __future__ import annotations

import pytest

from scalar.analysis.revision import Evidence, apply_rules
from scalar.analysis.symbolic_analyst import SymbolicAnalyst, dominant_cause
from scalar.analysis.trajectory import Change, Execution, render
from scalar.skills import load_bundled_kb
from scalar.skills.expressions import parse_count_expr
from scalar.symbolic.registry import UNSEEN_DISTANCE, get_registry

REGISTRY = get_registry("classic")
KB = load_bundled_kb("classic")


def execution(skill, changes, start=None, outcome="success", cause=None, nearest=None, n=1):
    z = dict(start or {})
    end = dict(z)
    for change in changes:
        for key, delta in change.deltas.items():
            end[key] = end.get(key, 0.0) + delta
    return Execution(
        skill,
        n,
        outcome,
        z,
        end,
        tuple(changes),
        {"NOOP": 3},
        10,
        death_cause=cause,
        nearest=nearest or {},
    )


def evidence(skill, executions, kind="success", n=1):
    return Evidence(kind, skill, n, tuple(executions))


def place_table(wood_used=2, extra=()):
    changes = [Change(3, "PLACE_TABLE", {"wood": -wood_used, "achievement:PLACE_TABLE": 1}), *extra]
    return execution("Place Table", changes, {"wood": 4})


def test_overestimated_consumption_is_lowered_to_what_successes_used():
    spec = KB.skill("Place Table")  # bundled: 4 wood
    revision = SymbolicAnalyst(REGISTRY).review(
        spec, KB, evidence("Place Table", [place_table()] * 3)
    )
    assert revision is not None
    assert str(revision.spec.consumption["wood"]) == "lambda n: 2"
    assert str(revision.spec.requirements["wood"]) == "lambda n: 2"
    assert any("consumption wood: lambda n: 4 -> lambda n: 2" in r for r in revision.reasons)


def test_the_smallest_use_among_successes_counts():
    """A success that also made a sword (1 more wood) does not raise the count."""
    sword = Change(5, "MAKE_WOOD_SWORD", {"wood": -1, "wood_sword": 1})
    runs = [place_table(), place_table(extra=[sword]), place_table()]
    revision = SymbolicAnalyst(REGISTRY).review(
        KB.skill("Place Table"), KB, evidence("Place Table", runs)
    )
    assert str(revision.spec.consumption["wood"]) == "lambda n: 2"


def test_items_collected_mid_skill_count_as_used():
    """The paper's MakeIronPickaxe example: endpoints alone would understate the need."""
    spec = KB.skill("Make Wood Pickaxe").model_copy(
        update={
            "requirements": {
                "wood": parse_count_expr("lambda n: 1"),
                "achievement:PLACE_TABLE": parse_count_expr("lambda n: 1"),
            },
            "consumption": {"wood": parse_count_expr("lambda n: 1")},
        }
    )
    changes = [
        Change(2, "DO", {"wood": 1}),
        Change(4, "MAKE_WOOD_PICKAXE", {"wood": -2, "wood_pickaxe": 1}),
    ]
    runs = [execution("Make Wood Pickaxe", changes, {"wood": 1})] * 2
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Make Wood Pickaxe", runs))
    assert str(revision.spec.consumption["wood"]) == "lambda n: 2"
    assert str(revision.spec.requirements["wood"]) == "lambda n: 2"
    assert (
        revision.spec.requirements["achievement:PLACE_TABLE"]
        == spec.requirements["achievement:PLACE_TABLE"]
    )


def test_correct_spec_is_kept():
    spec = KB.skill("Place Table").model_copy(
        update={
            "requirements": {"wood": parse_count_expr("lambda n: 2")},
            "consumption": {"wood": parse_count_expr("lambda n: 2")},
        }
    )
    assert (
        SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Place Table", [place_table()] * 2))
        is None
    )


def test_a_tool_is_never_dropped_without_proof():
    spec = KB.skill("Collect Stone")  # requires wood_pickaxe, which no change shows
    runs = [execution("Collect Stone", [Change(1, "DO", {"stone": 1})], {"wood_pickaxe": 1})]
    assert SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Collect Stone", runs)) is None
    revised, notes = apply_rules(spec, {}, {}, evidence("Collect Stone", runs), KB, REGISTRY)
    assert "wood_pickaxe" in revised.requirements and any("kept" in n for n in notes)


def test_a_success_without_the_tool_proves_it_unneeded():
    spec = KB.skill("Collect Stone")
    runs = [execution("Collect Stone", [Change(1, "DO", {"stone": 1})], {"wood_pickaxe": 0})]
    revised, _ = apply_rules(spec, {}, {}, evidence("Collect Stone", runs), KB, REGISTRY)
    assert "wood_pickaxe" not in revised.requirements


def test_rules_keep_requirements_a_superset_and_refuse_unknown_keys():
    spec = KB.skill("Place Table")
    wood = parse_count_expr("lambda n: 3")
    revised, notes = apply_rules(
        spec,
        {"achievement:EAT_PLANT": wood, "nonsense": wood},
        {"wood": wood},
        evidence("Place Table", []),
        KB,
        REGISTRY,
    )
    assert revised.requirements["wood"] == wood and "nonsense" not in revised.requirements
    assert any("not a factor" in n for n in notes)


@pytest.mark.parametrize(
    "outcome,cause,nearest,expected",
    [
        ("death", "health", {}, "death (health)"),
        ("death", "food", {}, "death (food)"),
        ("unfinished", None, {"closest:IRON": UNSEEN_DISTANCE}, "never near IRON"),
        ("unfinished", None, {"closest:IRON": 4.0}, "timeout"),
    ],
)
def test_dominant_failure_cause(outcome, cause, nearest, expected):
    runs = [execution("Collect Iron", [], outcome=outcome, cause=cause, nearest=nearest)] * 3
    assert dominant_cause(runs, "closest:IRON") == (expected, 1.0)


def test_failure_by_damage_adds_a_sword_from_the_kb_gains():
    spec = KB.skill("Collect Iron")
    runs = [
        execution(
            "Collect Iron",
            [Change(9, "NOOP", {"intrinsic:health": -9})],
            {"intrinsic:health": 9},
            outcome="death",
            cause="health",
        )
    ] * 4
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Collect Iron", runs, "failure"))
    assert revision is not None and revision.details["cause"] == "death (health)"
    assert "wood_sword" in revision.spec.requirements
    assert spec.requirements.items() <= revision.spec.requirements.items()


def test_failure_never_near_the_block_adds_a_pickaxe():
    spec = KB.skill("Collect Diamond").model_copy(update={"requirements": {}})
    runs = [
        execution(
            "Collect Diamond",
            [],
            outcome="unfinished",
            nearest={"closest:DIAMOND": UNSEEN_DISTANCE},
        )
    ] * 2
    revision = SymbolicAnalyst(REGISTRY).review(
        spec, KB, evidence("Collect Diamond", runs, "failure")
    )
    assert list(revision.spec.requirements) == ["wood_pickaxe"]


def test_render_has_the_paper_sections():
    text = render(place_table())
    assert "ACTION SUMMARY:" in text and "TIMESTEPS WITH CHANGES:" in text
    assert "t=3 action=PLACE_TABLE: wood -2, achievement:PLACE_TABLE +1" in text
    assert Execution.from_dict(place_table().to_dict()) == place_table()
