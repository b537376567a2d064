"""Section 3.1 filtering (feasibility, novelty) and the graph checks of ``kb validate``."""

from __future__ import annotations

from pathlib import Path

from scalar.planner import graph_problems, validate_skills
from scalar.skills import KnowledgeBase, load_bundled_kb, load_kb

KB_DIR = Path(__file__).resolve().parents[1] / "data" / "kb"


def kb_of(*skills: dict, goals: tuple[str, ...] = ()) -> KnowledgeBase:
    return KnowledgeBase.model_validate(
        {
            "schema_version": 1,
            "env": "classic",
            "tutorial": "t",
            "provenance": "test",
            "goals": goals,
            "skills": skills,
        }
    )


WOOD = {
    "skill_name": "Collect Wood",
    "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
}
CHOP = {
    "skill_name": "Chop Trees",
    "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
}
SWORD = {
    "skill_name": "Make Sword",
    "gain": {"wood_sword": {"type": "inventory", "expression": "lambda n: 1"}},
    "requirements": {"wood": "lambda n: 1"},
    "consumption": {"wood": "lambda n: 1"},
}
DIAMOND = {
    "skill_name": "Collect Diamond",
    "gain": {"diamond": {"type": "inventory", "expression": "lambda n: n"}},
    "requirements": {"iron_pickaxe": "lambda n: 1"},
}


def test_bundled_and_true_kbs_keep_every_skill() -> None:
    for kb in (
        load_bundled_kb("classic"),
        load_bundled_kb("craftax"),
        load_kb(KB_DIR / "classic_true_recipes.json"),
    ):
        report = validate_skills(kb)
        assert report.discarded == ()
        assert set(report.accepted) == {s.skill_name for s in kb.skills}
        assert graph_problems(kb) == []


def test_duplicate_is_discarded_as_not_novel() -> None:
    report = validate_skills(kb_of(WOOD, CHOP, SWORD))
    assert report.accepted == ("Collect Wood", "Make Sword")
    (item,) = report.discarded
    assert item.skill == "Chop Trees"
    assert item.reason.startswith("not novel") and "Collect Wood" in item.reason


def test_unreachable_requirement_is_discarded_as_infeasible() -> None:
    report = validate_skills(kb_of(WOOD, DIAMOND))
    (item,) = report.discarded
    assert item.skill == "Collect Diamond"
    assert "infeasible" in item.reason and "iron_pickaxe" in item.reason
    assert "no skill gains 'iron_pickaxe'" in item.reason


def test_feasibility_is_layered_not_kb_ordered() -> None:
    report = validate_skills(kb_of(SWORD, WOOD))  # the sword comes first but needs wood
    assert report.accepted == ("Collect Wood", "Make Sword")
    assert report.layers == {"Collect Wood": 1, "Make Sword": 2}


def test_higher_tier_is_novel() -> None:
    kb = KnowledgeBase.model_validate(
        {
            "schema_version": 1,
            "env": "craftax",
            "tutorial": "t",
            "provenance": "test",
            "skills": [
                {
                    "skill_name": "Wood Pick",
                    "gain": {"pickaxe": {"type": "inventory", "expression": "lambda n: 1"}},
                },
                {
                    "skill_name": "Stone Pick",
                    "gain": {"pickaxe": {"type": "inventory", "expression": "lambda n: 2"}},
                    "requirements": {"pickaxe": "lambda n: 1"},
                },
                {
                    "skill_name": "Wood Pick Again",
                    "gain": {"pickaxe": {"type": "inventory", "expression": "lambda n: 1"}},
                },
            ],
        }
    )
    report = validate_skills(kb)
    assert report.accepted == ("Wood Pick", "Stone Pick")
    assert [d.skill for d in report.discarded] == ["Wood Pick Again"]


def test_graph_problems_report_cycles_and_unreachable_goals() -> None:
    kb = load_kb(KB_DIR / "cyclic.json")
    problems = graph_problems(kb, extra_goals=["nonsense_goal"])
    text = [str(p) for p in problems]
    assert any("cycle" in t and "Make Wood Pickaxe" in t and "Collect Stone" in t for t in text)
    assert any(
        t.startswith("skills[3].requirements.iron_pickaxe (Collect Diamond): can never run")
        for t in text
    )
    assert any(t.startswith("goals[0]: goal 'collect_diamond' is unreachable") for t in text)
    assert any(t.startswith("--goal 'nonsense_goal': unknown goal") for t in text)
    assert not any(t.startswith("goals[1]") for t in text)  # collect_wood is fine
    assert all(p.severity == "error" for p in problems)


def test_not_novel_is_a_warning() -> None:
    problems = graph_problems(kb_of(WOOD, CHOP))
    assert [(p.path, p.severity) for p in problems] == [("skills[1]", "warning")]
