"""Planner behaviour on the paper's example, the true recipes, the bundled priors and edge cases."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import pytest

from scalar.planner import (
    CycleError,
    FactGoal,
    InfeasibleGoalError,
    PlanningError,
    SimulationError,
    SkillGoal,
    initial_state,
    plan,
    simulate,
)
from scalar.planner.plan import PlanStep
from scalar.skills import KnowledgeBase, load_bundled_kb, load_kb
from scalar.skills.expressions import parse_count_expr
from scalar.symbolic.registry import get_registry

KB_DIR = Path(__file__).resolve().parents[1] / "data" / "kb"
CLASSIC = get_registry("classic")


def true_classic() -> KnowledgeBase:
    return load_kb(KB_DIR / "classic_true_recipes.json")


def true_craftax() -> KnowledgeBase:
    return load_kb(KB_DIR / "craftax_true_recipes.json")


def shape(result) -> list[str]:
    return [s.skill for s in result.steps]


def with_counts(steps: list[PlanStep], counts: dict[str, int]) -> list[PlanStep]:
    """The same steps with some gathering counts replaced."""
    return [
        PlanStep(s.skill, counts.get(s.skill, s.n), s.layer, s.requirements, s.consumption, s.gain)
        for s in steps
    ]


def simulates(kb: KnowledgeBase, steps: list[PlanStep]) -> bool:
    try:
        simulate(kb.skills, steps, CLASSIC, initial_state(CLASSIC))
    except SimulationError:
        return False
    return True


@pytest.mark.parametrize("kb_factory", [true_classic, lambda: load_bundled_kb("classic")])
def test_stone_pickaxe_has_the_papers_shape_with_minimal_counts(kb_factory) -> None:
    kb = kb_factory()
    result = plan(kb, SkillGoal("Make Stone Pickaxe"))
    assert shape(result) == [
        "Collect Wood",
        "Place Table",
        "Make Wood Pickaxe",
        "Collect Stone",
        "Make Stone Pickaxe",
    ]
    k, m = result.steps[0].n, result.steps[3].n
    # k and m from the KB: wood must cover the table, then the wood pickaxe, then the stone pickaxe.
    req = {
        s: kb.skill(s).requirements
        for s in ("Place Table", "Make Wood Pickaxe", "Make Stone Pickaxe")
    }
    use = {s: kb.skill(s).consumption for s in req}

    def r(skill: str, key: str) -> int:
        return req[skill][key].ceil(1) if key in req[skill] else 0

    def c(skill: str, key: str) -> int:
        return use[skill][key].ceil(1) if key in use[skill] else 0

    table, wood_pick, stone_pick = "Place Table", "Make Wood Pickaxe", "Make Stone Pickaxe"
    expected_k = max(
        r(table, "wood"),
        c(table, "wood") + r(wood_pick, "wood"),
        c(table, "wood") + c(wood_pick, "wood") + r(stone_pick, "wood"),
    )
    assert (k, m) == (expected_k, r(stone_pick, "stone"))
    # Brute force: no smaller pair of counts works, and the chosen one does.
    steps = list(result.steps)
    assert simulates(kb, steps)
    for k2, m2 in itertools.product(range(1, k + 1), range(1, m + 1)):
        if (k2, m2) != (k, m):
            assert not simulates(kb, with_counts(steps, {"Collect Wood": k2, "Collect Stone": m2}))
    assert result.prerequisites == result.steps[:-1]


def test_true_classic_diamond_totals_are_the_games_minimal_needs() -> None:
    # Read from craftax 1.6.1, craftax/craftax_classic/game_logic.py:
    #   table: wood >= 2, uses 2 (591, 607); wood pickaxe: wood 1 (404-415);
    #   stone pickaxe: wood 1 + stone 1 (423-436); furnace: stone 1, no table (617-633);
    #   iron pickaxe: wood 1 + stone 1 + iron 1 + coal 1, table and furnace nearby (444-468);
    #   mining stone/coal needs the wood pickaxe, iron the stone pickaxe, diamond the iron one
    #   (208, 229, 248, 267). So diamond needs 2+1+1+1 = 5 wood, 1+1+1 = 3 stone, 1 coal, 1 iron.
    result = plan(true_classic(), "collect_diamond")
    assert result.gathered == {"wood": 5, "stone": 3, "coal": 1, "iron": 1, "diamond": 1}
    assert shape(result)[-2:] == ["Make Iron Pickaxe", "Collect Diamond"]
    assert result.final_state["achievement:COLLECT_DIAMOND"] == 1


def test_true_craftax_totals() -> None:
    kb = true_craftax()
    # Same recipes as Classic in craftax/craftax/game_logic.py (527-600, 841): 5 wood, 3 stone.
    assert plan(kb, "collect_diamond").gathered == {
        "wood": 5,
        "stone": 3,
        "coal": 1,
        "iron": 1,
        "diamond": 1,
    }
    # The overworld ladder starts open (world_gen.py:665-667), so the mines need only 8 kills.
    mines = plan(kb, "enter_gnomish_mines")
    assert shape(mines) == ["Enter Dungeon", "Defeat Dungeon Monsters", "Enter Gnomish Mines"]
    assert mines.steps[1].n == 8 and mines.gathered == {}


def test_bundled_classic_diamond_reproduces_the_papers_prior_totals() -> None:
    kb = load_bundled_kb("classic")
    explicit = plan(kb, "collect_diamond")
    assert explicit.gathered == {"wood": 11, "stone": 12, "coal": 1, "iron": 3, "diamond": 1}
    merged = plan(kb, "collect_diamond", merge_ephemeral=True)
    # Appendix D.2 accounting (each crafting skill places its own table): the paper's ~19 wood
    # and 3 iron (its 11 stone plus the one stone our KB keeps for the iron pickaxe).
    assert merged.gathered == {"wood": 19, "stone": 12, "coal": 1, "iron": 3, "diamond": 1}


def test_cap_splits_collection() -> None:
    result = plan(load_bundled_kb("classic"), "collect_diamond")
    woods = [s.n for s in result.steps if s.skill == "Collect Wood"]
    assert woods[0] == 9 and len(woods) == 2  # Get Wood(9) -> Place Table -> Get Wood(k)
    assert shape(result)[:3] == ["Collect Wood", "Place Table", "Collect Wood"]
    for state in result.states:
        assert all(state.get(k, 0) <= 9 for k in ("wood", "stone", "coal", "iron", "diamond"))


def test_tools_are_never_made_twice() -> None:
    for kb in (load_bundled_kb("classic"), true_classic()):
        for goal in ("collect_diamond", "make_iron_sword", "defeat_skeleton"):
            names = shape(plan(kb, goal))
            makers = [n for n in names if n.startswith(("Make", "Place"))]
            assert len(makers) == len(set(makers)), (goal, names)


def test_merge_folds_ephemeral_skills_into_their_users() -> None:
    kb = load_bundled_kb("classic")
    result = plan(kb, SkillGoal("Make Stone Pickaxe"), merge_ephemeral=True)
    assert "Place Table" not in shape(result)
    last = result.steps[-1]
    assert last.absorbed == (("Place Table", 1),)
    # D.2: the frontier asks for the table's wood instead of a table next to the agent.
    assert last.requirements == {"wood": 6, "stone": 3, "wood_pickaxe": 1}
    assert (
        "achievement:PLACE_TABLE" not in result.final_state
        or result.final_state["achievement:PLACE_TABLE"] == 0
    )


def test_merge_matches_appendix_d2_example() -> None:
    """'If PlaceCraftingTable requires 4 wood, CraftPickaxe requires {6 wood, 1 iron}.'"""
    kb = KnowledgeBase.model_validate(
        {
            "schema_version": 1,
            "env": "classic",
            "tutorial": "t",
            "provenance": "test",
            "skills": [
                {
                    "skill_name": "Get Wood",
                    "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
                },
                {
                    "skill_name": "Get Iron",
                    "gain": {"iron": {"type": "inventory", "expression": "lambda n: n"}},
                },
                {
                    "skill_name": "Place Table",
                    "ephemeral": True,
                    "gain": {
                        "achievement:PLACE_TABLE": {
                            "type": "achievement",
                            "expression": "lambda n: 1",
                        }
                    },
                    "requirements": {"wood": "lambda n: 4"},
                    "consumption": {"wood": "lambda n: 4"},
                },
                {
                    "skill_name": "Craft Pickaxe",
                    "gain": {"iron_pickaxe": {"type": "inventory", "expression": "lambda n: 1"}},
                    "requirements": {
                        "wood": "lambda n: 2",
                        "iron": "lambda n: 1",
                        "achievement:PLACE_TABLE": "lambda n: 1",
                    },
                    "consumption": {"wood": "lambda n: 2", "iron": "lambda n: 1"},
                },
            ],
        }
    )
    merged = plan(kb, SkillGoal("Craft Pickaxe"), merge_ephemeral=True)
    assert merged.steps[-1].requirements == {"wood": 6, "iron": 1}
    explicit = plan(kb, SkillGoal("Craft Pickaxe"))
    assert explicit.steps[-1].requirements == {"wood": 2, "iron": 1, "achievement:PLACE_TABLE": 1}
    assert "Place Table" in shape(explicit)


def test_prerequisites_sit_in_earlier_layers() -> None:
    for kb, goal in [
        (load_bundled_kb("classic"), "collect_diamond"),
        (load_bundled_kb("craftax"), "enter_gnomish_mines"),
    ]:
        result = plan(kb, goal)
        for i, step in enumerate(result.steps):
            before = result.states[i - 1] if i else result.initial
            for key, need in step.requirements.items():
                if result.initial.get(key, 0) >= need:
                    continue
                producers = [s for s in result.steps[:i] if s.gain.get(key, 0) > 0]
                assert producers, (step.skill, key)
                assert min(s.layer for s in producers) < step.layer
                assert before.get(key, 0) >= need


@pytest.mark.parametrize(
    ("goal", "factor", "amount", "last"),
    [
        ("enter_dungeon", "achievement:ENTER_DUNGEON", 1, "Enter Dungeon"),
        ("unlock_gnomish_ladder", "level:monsters_killed_1", 8, "Defeat Dungeon Monsters"),
        ("enter_gnomish_mines", "achievement:ENTER_GNOMISH_MINES", 1, "Enter Gnomish Mines"),
    ],
)
def test_craftax_goals(goal: str, factor: str, amount: int, last: str) -> None:
    for kb in (load_bundled_kb("craftax"), true_craftax()):
        result = plan(kb, goal)
        assert result.goal == FactGoal(factor, amount)
        assert shape(result)[-1] == last
        assert result.final_state[factor] >= amount
    bundled = plan(load_bundled_kb("craftax"), goal)
    if goal != "enter_dungeon":
        assert {"Find Bow", "Make Arrows", "Enter Dungeon"} <= set(shape(bundled))


def test_goal_already_true_gives_an_empty_plan() -> None:
    result = plan(true_craftax(), FactGoal("level:monsters_killed_0", 8))
    assert result.steps == () and result.gathered == {}


def test_missing_producer_names_the_factor() -> None:
    kb = true_classic()
    kb = kb.with_skills([s.skill_name for s in kb.skills if s.skill_name != "Collect Iron"])
    with pytest.raises(InfeasibleGoalError) as info:
        plan(kb, "collect_diamond")
    assert "iron" in info.value.missing
    assert "no skill gains 'iron'" in str(info.value)


def test_cycle_is_a_clear_error_not_a_hang() -> None:
    kb = load_kb(KB_DIR / "cyclic.json")
    with pytest.raises(CycleError) as info:
        plan(kb, "stone>=1")
    assert set(info.value.cycle) == {"Make Wood Pickaxe", "Collect Stone"}
    assert "cycle" in str(info.value)
    assert sys.getrecursionlimit() > 0  # the search is iterative; nothing to exhaust


def test_requirement_above_cap_is_reported() -> None:
    kb = KnowledgeBase.model_validate(
        {
            "schema_version": 1,
            "env": "classic",
            "tutorial": "t",
            "provenance": "test",
            "skills": [
                {
                    "skill_name": "Get Wood",
                    "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
                },
                {
                    "skill_name": "Make Many",
                    "gain": {"wood_sword": {"type": "inventory", "expression": "lambda n: 1"}},
                    "requirements": {"wood": "lambda n: 6*n"},
                    "consumption": {"wood": "lambda n: 6*n"},
                },
            ],
        }
    )
    with pytest.raises(PlanningError, match="above the cap 9"):
        plan(kb, SkillGoal("Make Many", 2))
    assert plan(kb, SkillGoal("Make Many", 1)).steps[0].n == 6


def test_post_passes_drop_redundant_steps_and_fill_to_cap() -> None:
    from scalar.planner.frontload import front_load, prune_redundant
    from scalar.planner.operators import Operator

    def cap(key: str) -> int | None:
        return CLASSIC[key].cap

    gather = Operator("Collect Wood", 5, {}, {}, {"wood": 5})
    keep = Operator("Make Wood Sword", 1, {"wood": 5}, {}, {"wood_sword": 1})
    again = Operator("Collect Wood", 3, {}, {}, {"wood": 3})  # wood is still 5 here
    assert prune_redundant([gather, keep, again], {}, cap, keep_last=False) == [gather, keep]
    assert prune_redundant([gather, keep, again], {}, cap, keep_last=True) == [gather, keep, again]
    kb = true_classic()
    table = Operator("Place Table", 1, {"wood": 2}, {"wood": 2}, {"achievement:PLACE_TABLE": 1})
    pick = Operator("Make Wood Pickaxe", 1, {"wood": 1}, {"wood": 1}, {"wood_pickaxe": 1})
    ops = [
        Operator("Collect Wood", 2, {}, {}, {"wood": 2}),
        table,
        Operator("Collect Wood", 1, {}, {}, {"wood": 1}),
        pick,
    ]
    filled = front_load(ops, kb.skills, {}, cap)
    assert [(op.skill, op.n) for op in filled] == [
        ("Collect Wood", 3),
        ("Place Table", 1),
        ("Make Wood Pickaxe", 1),
    ]


def test_planner_and_cli_never_import_jax() -> None:
    import subprocess

    code = (
        "import sys, scalar.planner, scalar.skills, scalar.cli.skills_cli, scalar.planner.render\n"
        "from scalar.planner import plan\n"
        "from scalar.skills import load_bundled_kb\n"
        "plan(load_bundled_kb('classic'), 'collect_diamond')\n"
        "assert 'jax' not in sys.modules, 'jax was imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize(
    "goal,folded,merged,explicit",
    [
        # each crafting skill places its own table (2 wood in the game) and furnace (1 stone)
        ("make_wood_pickaxe", [(), (("Place Table", 1),)], {"wood": 3}, {"wood": 3}),
        (
            "make_stone_pickaxe",
            [(), (("Place Table", 1),), (), (("Place Table", 1),)],
            {"wood": 6, "stone": 1},
            {"wood": 4, "stone": 1},
        ),
        (
            "make_iron_pickaxe",
            [(), (("Place Table", 1),), (), (), (("Place Table", 1),), (), None],
            {"wood": 9, "stone": 3, "coal": 1, "iron": 1},
            {"wood": 5, "stone": 3, "coal": 1, "iron": 1},
        ),
    ],
)
def test_substituted_totals_on_the_true_classic_recipes(goal, folded, merged, explicit) -> None:
    """Ephemeral substitution in training (issue 13, item 1): the plan a run trains
    carries the wood and stone of every table and furnace its skills place themselves."""
    kb = true_classic()
    result = plan(kb, goal, merge_ephemeral=True)
    assert not {"Place Table", "Place Furnace"} & set(shape(result))
    for step, expected in zip(result.steps, folded, strict=True):
        if expected is not None:
            assert step.absorbed == expected, step
    assert result.gathered == merged and result.consumed == merged
    assert plan(kb, goal).gathered == explicit
    last = result.steps[-1]
    if goal == "make_iron_pickaxe":
        assert {name for name, _ in last.absorbed} == {"Place Table", "Place Furnace"}
        # the frontier holds what the pickaxe, its table and its furnace use up
        assert last.requirements["wood"] == 3 and last.requirements["stone"] == 2
    # nothing a folded skill places carries over to later steps
    assert all(state.get("achievement:PLACE_TABLE", 0) == 0 for state in result.states)


def test_substituted_totals_on_the_true_craftax_recipes() -> None:
    kb = true_craftax()
    merged = plan(kb, SkillGoal("Make Stone Pickaxe"), merge_ephemeral=True)
    assert "Place Table" not in shape(merged)
    explicit = plan(kb, SkillGoal("Make Stone Pickaxe"))
    # the second table costs what the first did
    table = kb.skill("Place Table").consumption["wood"].ceil(1)
    assert merged.gathered["wood"] == explicit.gathered["wood"] + table


def test_substitution_splits_collection_at_the_cap_when_a_table_costs_more() -> None:
    """table_3_wood's count in the KB: the iron pickaxe's plan needs 12 wood, above the
    cap of 9, so collection is split and every state stays within the cap."""
    kb = true_classic()
    table = kb.skill("Place Table")
    three = parse_count_expr("lambda n: 3")
    kb = kb.model_copy(
        update={
            "skills": tuple(
                s.model_copy(
                    update={"requirements": {"wood": three}, "consumption": {"wood": three}}
                )
                if s.skill_name == table.skill_name
                else s
                for s in kb.skills
            )
        }
    )
    result = plan(kb, "make_iron_pickaxe", merge_ephemeral=True)
    assert result.gathered["wood"] == 12
    assert [s.skill for s in result.steps].count("Collect Wood") >= 2
    assert all(state.get("wood", 0) <= 9 for state in result.states)
