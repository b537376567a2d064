"""The symbolic analyst and the revision rules, on hand-built executions."""

from __future__ import annotations

import pytest

from scalar.analysis.revision import Evidence, apply_rules, spec_diff
from scalar.analysis.symbolic_analyst import SymbolicAnalyst, dominant_cause
from scalar.analysis.trajectory import Change, Execution, render
from scalar.skills import load_bundled_kb
from scalar.skills.expressions import parse_count_expr
from scalar.skills.schema import SURVIVAL_DISCOUNT, SURVIVAL_SHAPING, reward_of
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


def test_a_table_placed_while_collecting_stone_is_not_a_cost_of_stone():
    """The probe run's oscillation: successes that placed a table on the way made
    Collect Stone 'consume' wood. The decrease coincides with Place Table's gain."""
    spec = KB.skill("Collect Stone")
    table = Change(3, "PLACE_TABLE", {"wood": -2, "achievement:PLACE_TABLE": 1})
    mine = Change(6, "DO", {"stone": 1, "achievement:COLLECT_STONE": 1})
    runs = [
        execution("Collect Stone", [table, mine], {"wood": 2, "wood_pickaxe": 1}),
        execution("Collect Stone", [table, mine], {"wood": 2, "wood_pickaxe": 1}),
    ]
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Collect Stone", runs))
    assert revision is None  # nothing of its own was used up
    # a second table (no achievement any more) is attributed by its action alone
    again = Change(3, "PLACE_TABLE", {"wood": -2})
    runs = [execution("Collect Stone", [again, mine], {"wood": 2, "wood_pickaxe": 1})] * 2
    assert SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Collect Stone", runs)) is None


def test_a_pickaxe_that_places_its_own_table_consumes_only_its_own_wood():
    """Make Wood Pickaxe's successes re-placed a table first (ephemeral substitution):
    2 wood went to the table, 1 to the pickaxe; the pickaxe's count is 1, not 3."""
    spec = KB.skill("Make Wood Pickaxe")  # bundled: 3 wood
    changes = [
        Change(1, "PLACE_TABLE", {"wood": -2}),
        Change(4, "MAKE_WOOD_PICKAXE", {"wood": -1, "wood_pickaxe": 1}),
    ]
    runs = [execution("Make Wood Pickaxe", changes, {"wood": 3})] * 3
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Make Wood Pickaxe", runs))
    assert str(revision.spec.consumption["wood"]) == "lambda n: 1"
    assert revision.details["consumed_per_success"]["wood"] == [1.0, 1.0, 1.0]
    assert revision.details["attributed_to_other_skills"] == {"Place Table": {"wood": 2.0}}


def test_a_placing_action_that_did_nothing_is_nobodys_work():
    """A failed PLACE_TABLE seen only because food ran down on that step is not a table:
    cut there, Place Table would look as if it consumed nothing (the demo run's bug)."""
    from scalar.analysis.attribution import Attribution, absorbed_part

    attribution = Attribution(KB, KB.skill("Make Wood Pickaxe"))
    hungry = Change(1, "PLACE_TABLE", {"intrinsic:food": -1})
    table = Change(3, "PLACE_TABLE", {"wood": -2})
    make = Change(5, "MAKE_WOOD_PICKAXE", {"wood": -1, "wood_pickaxe": 1})
    assert attribution.owner(hungry) is None and attribution.owner(table) == "Place Table"
    run = execution("Make Wood Pickaxe", [hungry, table, make], {"wood": 3})
    part = absorbed_part(run, attribution, "Place Table", 1)
    assert part.changes == (hungry, table) and part.consumed({"wood"}) == {"wood": 2.0}


def test_a_decrease_no_skill_explains_stays_the_skills_own():
    """Attribution hides nothing the KB cannot account for."""
    spec = KB.skill("Collect Stone")
    odd = Change(2, "NOOP", {"wood": -1})
    mine = Change(6, "DO", {"stone": 1})
    runs = [execution("Collect Stone", [odd, mine], {"wood": 1, "wood_pickaxe": 1})] * 2
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Collect Stone", runs))
    assert str(revision.spec.consumption["wood"]) == "lambda n: 1"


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
        ("death", "lava", {}, "death (lava)"),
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


def damage_deaths(skill, start, cause="health"):
    hit = Change(9, "NOOP", {"intrinsic:health": -9})
    start = {"intrinsic:health": 9} | start
    return [execution(skill, [hit], start, outcome="death", cause=cause)] * 4


def test_a_sword_the_agents_already_held_is_not_proposed_again():
    """Collect Diamond, whose plan makes a wood sword for Collect Iron: agents that die of
    damage with it in hand get the next tier, not the sword they had (a diamond run
    restarted its goal for a revision that changed nothing it did)."""
    spec = KB.skill("Collect Diamond")
    held = damage_deaths("Collect Diamond", {"wood_sword": 1, "iron_pickaxe": 1})
    revision = SymbolicAnalyst(REGISTRY).review(
        spec, KB, evidence("Collect Diamond", held, "failure")
    )
    assert revision is not None and revision.details["proposed"] == ["stone_sword"]
    assert "wood_sword" not in revision.spec.requirements
    # held by a minority of the failures: the weakest tier still comes first
    few = held[:1] + damage_deaths("Collect Diamond", {"iron_pickaxe": 1})
    revision = SymbolicAnalyst(REGISTRY).review(
        spec, KB, evidence("Collect Diamond", few, "failure")
    )
    assert revision.details["proposed"] == ["wood_sword"]


def test_lava_deaths_propose_nothing_and_keep_the_spec():
    spec = KB.skill("Collect Diamond")
    runs = damage_deaths("Collect Diamond", {"iron_pickaxe": 1}, cause="lava")
    analyst = SymbolicAnalyst(REGISTRY)
    revision = analyst.review(spec, KB, evidence("Collect Diamond", runs, "failure"))
    # unchanged, with what was found for analysis.jsonl
    assert revision.spec == spec
    assert revision.reasons == (
        "dominant failure: death (lava) in 100% of 4 failures",
        "nothing to add: no gain in the KB answers it",
    )


def test_deaths_split_over_causes_still_outweigh_executions_cut_short():
    """Eat Plant at ~300 steps of 600: 3 dead of drink, 2 of food, 1 of zombies, 4 still
    alive when the recording stopped. Most of them died, and most of those of drink:
    not a timeout, as the 4 alone would have made it."""
    spec = KB.skill("Eat Plant")
    alive = [execution("Eat Plant", [], outcome="unfinished")] * 4
    damage = [execution("Eat Plant", [], outcome="death", cause="health")]
    fails = alive + died_of("drink", count=3) + died_of("food", count=2) + damage
    assert dominant_cause(fails, None) == ("death (drink)", 3 / 10)
    # more cut short than dead: a timeout, as before
    assert dominant_cause(alive + died_of("drink", count=3), None) == ("timeout", 4 / 7)
    revision = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Eat Plant", fails, "failure"))
    assert revision.details["cause"] == "death (drink)"
    assert reward_of(revision.spec).survival_needs == ("drink",)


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


NEEDS = ("food", "drink", "energy")


def died_of(need: str, skill: str = "Eat Plant", count: int = 4):
    change = Change(300, "NOOP", {f"intrinsic:{need}": -1, "intrinsic:health": -9})
    start = {f"intrinsic:{need}": 1, "intrinsic:health": 9, "achievement:PLACE_PLANT": 1}
    return [execution(skill, [change], start, outcome="death", cause=need)] * count


@pytest.mark.parametrize("need", ["food", "drink", "energy"])
@pytest.mark.parametrize("skill", ["Eat Plant", "Collect Iron", "Eat Cow"])
def test_death_by_a_need_rewards_that_need_and_adds_no_prerequisite(need, skill):
    """The paper's failure prompt: no once-per-episode achievement (Eat Cow, Collect
    Drink) as a prerequisite against dying of a need; the skill learns to stay alive,
    and its reward now pays for the need it died of, that one only, over a horizon
    as long as a wait (SURVIVAL_DISCOUNT; the skill restarts)."""
    spec = KB.skill(skill)
    analyst = SymbolicAnalyst(REGISTRY)
    revision = analyst.review(spec, KB, evidence(skill, died_of(need, skill), "failure"))
    assert revision is not None and revision.spec != spec
    assert revision.spec.requirements == spec.requirements  # no prerequisite added
    assert revision.spec.consumption == spec.consumption and revision.spec.gain == spec.gain
    before, after = reward_of(spec), reward_of(revision.spec)
    assert before.survival == 0.0 and after.survival == SURVIVAL_SHAPING
    assert after.survival_needs == (need,) and after.weighed_needs() == (need,)
    # restoring pays, the drain is not charged (charged, it taught Eat Plant to sleep)
    assert after.survival_drain == 0.0 and after.drain() == 0.0
    assert before.discount is None and after.discount == SURVIVAL_DISCOUNT
    unshaped = after.model_copy(
        update={"survival": 0.0, "survival_needs": None, "survival_drain": None, "discount": None}
    )
    assert unshaped == before  # nothing else changed
    # what RUN_DIR/specs, scalar history and the report show
    assert spec_diff(spec, revision.spec) == {
        "reward": {"survival": ["0", f"0.1 {need}"], "discount": [None, SURVIVAL_DISCOUNT]}
    }
    assert revision.details["cause"] == f"death ({need})"
    assert revision.reasons[0] == f"dominant failure: death ({need}) in 100% of 4 failures"
    assert "once-per-episode" in revision.reasons[1]
    assert revision.reasons[2].startswith(f"reward.survival 0 -> 0.1 {need}")
    assert "drained" not in revision.reasons[2]
    assert revision.reasons[3].startswith("reward.discount run's -> 0.997")
    # reviewed again with the shaping on: unchanged, and it says why
    again = analyst.review(revision.spec, KB, evidence(skill, died_of(need, skill), "failure"))
    assert again is not None and again.spec == revision.spec
    assert "already" in again.reasons[-1]
    # a later review that finds another need behind the deaths adds it, in table order
    other = next(n for n in ("food", "drink", "energy") if n != need)
    more = analyst.review(revision.spec, KB, evidence(skill, died_of(other, skill), "failure"))
    assert more is not None and more.spec != revision.spec
    weighed = reward_of(more.spec).weighed_needs()
    assert set(weighed) == {need, other} and list(weighed) == sorted(weighed, key=NEEDS.index)
    assert reward_of(more.spec).drain() == 0.0
    assert reward_of(more.spec).survival == SURVIVAL_SHAPING
    assert reward_of(more.spec).discount == SURVIVAL_DISCOUNT
    assert "discount" not in spec_diff(revision.spec, more.spec).get("reward", {})
    # all three named: stored as the default (absent), which weighs every need
    third = next(n for n in ("food", "drink", "energy") if n not in (need, other))
    last = analyst.review(more.spec, KB, evidence(skill, died_of(third, skill), "failure"))
    assert reward_of(last.spec).survival_needs is None
    assert reward_of(last.spec).weighed_needs() == NEEDS


def test_a_skill_shaped_without_the_discount_gets_it_and_a_higher_one_stays():
    """A skill already paid for the need it died of (shaped before reward.discount, or
    by hand) has its discount raised alone; one with a longer horizon keeps it."""
    base = KB.skill("Eat Plant")
    shaped = base.model_copy(
        update={
            "reward": reward_of(base).model_copy(update={"survival": 0.1, "survival_drain": 0.0})
        }
    )
    analyst = SymbolicAnalyst(REGISTRY)
    revision = analyst.review(shaped, KB, evidence("Eat Plant", died_of("energy"), "failure"))
    assert revision is not None and revision.spec != shaped
    assert reward_of(revision.spec).discount == SURVIVAL_DISCOUNT
    assert reward_of(revision.spec).model_copy(update={"discount": None}) == reward_of(shaped)
    assert spec_diff(shaped, revision.spec) == {"reward": {"discount": [None, SURVIVAL_DISCOUNT]}}
    assert [r for r in revision.reasons if r.startswith("reward.")] == [
        "reward.discount run's -> 0.997: staying alive pays at the end of the wait"
    ]
    longer = shaped.model_copy(
        update={"reward": reward_of(shaped).model_copy(update={"discount": 0.999})}
    )
    kept = analyst.review(longer, KB, evidence("Eat Plant", died_of("energy"), "failure"))
    assert kept is not None and kept.spec == longer and "already" in kept.reasons[-1]


def place_plant(planted: bool):
    """A Place Plant success: it planted its sapling, or walked up to one planted before."""
    plant = Change(4, "PLACE_PLANT", {"sapling": -1, "achievement:PLACE_PLANT": 1})
    walk = Change(2, "DO", {"intrinsic:food": -1})  # no placing: the plant was there
    return execution("Place Plant", [plant] if planted else [walk], {"sapling": 1})


def test_a_success_found_ready_made_is_no_evidence_of_what_the_skill_costs():
    """Found in runs/eat-plant-ne: one Place Plant success of 10 walked up to a sapling an
    earlier skill had planted, and the smallest use (0) took the sapling out of Place
    Plant's consumption, so the planner no longer spent a sapling on it."""
    spec = KB.skill("Place Plant")  # bundled: 1 sapling
    runs = [place_plant(True)] * 9 + [place_plant(False)]
    analyst = SymbolicAnalyst(REGISTRY)
    assert analyst.review(spec, KB, evidence("Place Plant", runs)) is None
    # with an overestimate to correct, the count comes from the successes that planted,
    # and the log says how many were found ready-made
    two = parse_count_expr("lambda n: 2")
    spec2 = spec.model_copy(
        update={"requirements": {"sapling": two}, "consumption": {"sapling": two}}
    )
    revision = analyst.review(spec2, KB, evidence("Place Plant", runs))
    assert str(revision.spec.consumption["sapling"]) == "lambda n: 1"
    assert revision.details["found_not_made"] == 1
    assert revision.details["successes"] == 9


def test_only_ready_made_successes_give_no_revision():
    spec = KB.skill("Place Plant")
    found = [place_plant(False)] * 10
    assert SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Place Plant", found)) is None


def test_a_placing_action_that_did_nothing_is_not_the_skills_work():
    """PLACE_TABLE pressed where nothing can be placed (only food ran down that step)."""
    from scalar.analysis.attribution import Attribution

    attribution = Attribution(KB, KB.skill("Place Table"))
    idle = execution("Place Table", [Change(1, "PLACE_TABLE", {"intrinsic:food": -1})])
    assert not attribution.made_here(idle)
    assert attribution.made_here(place_table())
    collect = Attribution(KB, KB.skill("Collect Wood"))  # no crafted gain: always its own
    assert collect.made_here(execution("Collect Wood", []))


def died_with(first: str, also: tuple[str, ...] = (), count: int = 4, left: float = 2.0):
    """Deaths from ``first`` with the needs in ``also`` at 0 as well (``first`` ran out
    first) and the rest at ``left``."""
    start = {"intrinsic:health": 9, "achievement:PLACE_PLANT": 1}
    start |= {f"intrinsic:{need}": left for need in NEEDS}
    changes = [Change(200, "NOOP", {f"intrinsic:{first}": -left})]
    changes += [Change(250, "NOOP", {f"intrinsic:{need}": -left}) for need in also]
    changes.append(Change(300, "NOOP", {"intrinsic:health": -9}))
    return [execution("Eat Plant", changes, start, outcome="death", cause=first)] * count


def test_an_exhausted_review_shapes_every_need_the_failures_ended_without():
    """Eat Plant's first review at ~200 steps: drink ran out first and food with it,
    energy was low but left. ``first`` pays for drink alone and leaves food to the next
    review; ``exhausted`` pays for both, and not for energy, which never ran out."""
    spec = KB.skill("Eat Plant")
    fails = died_with("drink", ("food",), count=5) + died_with("drink", count=3)
    first = SymbolicAnalyst(REGISTRY).review(spec, KB, evidence("Eat Plant", fails, "failure"))
    assert reward_of(first.spec).weighed_needs() == ("drink",)
    both = SymbolicAnalyst(REGISTRY, survival_needs="exhausted")
    revision = both.review(spec, KB, evidence("Eat Plant", fails, "failure"))
    after = reward_of(revision.spec)
    assert after.weighed_needs() == ("food", "drink") and after.survival == SURVIVAL_SHAPING
    assert after.discount == SURVIVAL_DISCOUNT and after.drain() == 0.0
    assert revision.details["exhausted"] == {"food": 5, "drink": 8, "energy": 0}
    assert revision.details["cause"] == "death (drink)"  # the cause read as before
    assert "also at 0 at the end of the failures: food 5" in revision.reasons
    assert any(r.startswith("reward.survival 0 -> 0.1 food+drink") for r in revision.reasons)
    # the same spec reviewed on the same evidence: nothing left to add
    again = both.review(revision.spec, KB, evidence("Eat Plant", fails, "failure"))
    assert again.spec == revision.spec and "already" in again.reasons[-1]


def test_an_exhausted_review_shapes_the_next_need_when_the_first_is_paid_for():
    """A review that finds the deaths still read food, already paid for, but energy at 0
    in 3 of 8: ``first`` changes nothing (the review period is spent), ``exhausted``
    adds energy; below a quarter of the failures it is not added."""
    spec = KB.skill("Eat Plant")
    fed = (
        SymbolicAnalyst(REGISTRY)
        .review(spec, KB, evidence("Eat Plant", died_with("food"), "failure"))
        .spec
    )
    assert reward_of(fed).weighed_needs() == ("food",)
    fails = died_with("food", ("energy",), count=3) + died_with("food", count=5)
    kept = SymbolicAnalyst(REGISTRY).review(fed, KB, evidence("Eat Plant", fails, "failure"))
    assert kept.spec == fed
    revision = SymbolicAnalyst(REGISTRY, survival_needs="exhausted").review(
        fed, KB, evidence("Eat Plant", fails, "failure")
    )
    assert reward_of(revision.spec).weighed_needs() == ("food", "energy")
    assert spec_diff(fed, revision.spec) == {
        "reward": {"survival": ["0.1 food", "0.1 food+energy"]}
    }
    assert any(
        r.startswith("reward.survival 0.1 food -> 0.1 food+energy: each point of energy")
        for r in revision.reasons
    )
    few = died_with("food", ("energy",), count=1) + died_with("food", count=7)
    below = SymbolicAnalyst(REGISTRY, survival_needs="exhausted").review(
        fed, KB, evidence("Eat Plant", few, "failure")
    )
    assert below.spec == fed


def test_an_unknown_survival_review_is_refused():
    with pytest.raises(ValueError, match="survival_needs must be one of first, exhausted"):
        SymbolicAnalyst(REGISTRY, survival_needs="all")
