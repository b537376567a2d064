"""Hypothesis strategies for random feasible Classic KBs (a layered DAG of skills).

Each key gets a producer whose requirements come only from keys produced
earlier, so the KB is feasible by construction. Amounts are kept small enough
that even with every ephemeral placement folded in (merge mode) no step needs
more than the inventory cap at once: placements need at most 2 of a resource,
other skills at most 3, and there are at most 3 placements.
"""

from __future__ import annotations

from typing import Any

from hypothesis import strategies as st

from scalar.planner.goals import FactGoal, Goal, SkillGoal
from scalar.skills.schema import KnowledgeBase

RESOURCES = ["wood", "stone", "coal", "iron", "diamond", "sapling"]
TOOLS = ["wood_pickaxe", "stone_pickaxe", "iron_pickaxe", "wood_sword", "stone_sword", "iron_sword"]
PLACES = ["achievement:PLACE_TABLE", "achievement:PLACE_FURNACE", "achievement:PLACE_PLANT"]
MARKS = ["achievement:EAT_COW", "achievement:DEFEAT_ZOMBIE", "achievement:WAKE_UP"]


def _kind(key: str) -> str:
    if key in RESOURCES:
        return "inventory"
    return "inventory" if key in TOOLS else "achievement"


def _gain(key: str, count: bool) -> dict[str, Any]:
    return {key: {"type": _kind(key), "expression": "lambda n: n" if count else "lambda n: 1"}}


@st.composite
def _skill(draw, key: str, earlier: list[str], name: str) -> dict[str, Any]:
    requirements: dict[str, str] = {}
    consumption: dict[str, str] = {}
    durable = [k for k in earlier if k not in RESOURCES]
    stocks = [k for k in earlier if k in RESOURCES]
    if key in RESOURCES:
        for tool in draw(
            st.lists(
                st.sampled_from([k for k in durable if k in TOOLS] or [""]), max_size=2, unique=True
            )
        ):
            if tool:
                requirements[tool] = "lambda n: 1"
        if stocks and draw(st.booleans()):  # a converter: n of an earlier resource per n made
            source = draw(st.sampled_from(stocks))
            requirements[source] = consumption[source] = "lambda n: n"
        return {
            "skill_name": name,
            "gain": _gain(key, True),
            "requirements": requirements,
            "consumption": consumption,
        }
    wanted = st.lists(
        st.sampled_from(earlier or [""]), min_size=min(1, len(earlier)), max_size=3, unique=True
    )
    needs = draw(wanted)
    if earlier and draw(st.integers(0, 3)) > 0:  # mostly chain on the previous key: deep plans
        needs = [earlier[-1], *(k for k in needs if k != earlier[-1])]
    for need in needs:
        if not need:
            continue
        if need in RESOURCES:
            amount = draw(st.integers(1, 2 if key in PLACES else 3))
            requirements[need] = f"lambda n: {amount}"
            used = amount if draw(st.integers(0, 2)) else draw(st.integers(0, amount))
            if used:
                consumption[need] = f"lambda n: {used}"
        else:
            requirements[need] = "lambda n: 1"
    spec: dict[str, Any] = {
        "skill_name": name,
        "gain": _gain(key, False),
        "requirements": requirements,
    }
    spec["consumption"] = consumption
    spec["ephemeral"] = key in PLACES
    return spec


@st.composite
def feasible_kbs(draw) -> KnowledgeBase:
    resources = draw(st.lists(st.sampled_from(RESOURCES), min_size=1, max_size=5, unique=True))
    tools = draw(st.lists(st.sampled_from(TOOLS), max_size=6, unique=True))
    places = draw(st.lists(st.sampled_from(PLACES), max_size=3, unique=True))
    marks = draw(st.lists(st.sampled_from(MARKS), max_size=3, unique=True))
    order = draw(st.permutations(resources + tools + places + marks))
    skills = []
    for i, key in enumerate(order):
        skills.append(draw(_skill(key, list(order[:i]), f"Make {i} {key.split(':')[-1]}")))
        if draw(st.integers(0, 4)) == 0:  # an alternative producer of the same key
            skills.append(draw(_skill(key, list(order[:i]), f"Alt {i} {key.split(':')[-1]}")))
    return _kb(skills)


def _kb(skills: list[dict[str, Any]]) -> KnowledgeBase:
    """A generated Classic KB around ``skills``."""
    data = {"schema_version": 1, "env": "classic", "tutorial": "t", "provenance": "hypothesis"}
    return KnowledgeBase.model_validate({**data, "skills": skills})


@st.composite
def goals_for(draw, kb: KnowledgeBase) -> Goal:
    deep = kb.skills[len(kb.skills) // 2 :]  # later skills have longer prerequisite chains
    spec = draw(st.sampled_from(deep))
    key = spec.primary_gain
    if draw(st.booleans()):
        n = draw(st.integers(1, 9)) if key in RESOURCES else 1
        return SkillGoal(spec.skill_name, n)
    return FactGoal(key, draw(st.integers(1, 9)) if key in RESOURCES else 1)


@st.composite
def heavy_chains(draw) -> KnowledgeBase:
    """Tools made one after another, each eating up to 3 wood and stone: totals pass the cap."""
    tools = draw(st.lists(st.sampled_from(TOOLS), min_size=3, max_size=6, unique=True))
    skills: list[dict[str, Any]] = [
        {"skill_name": "Get Wood", "gain": _gain("wood", True)},
        {
            "skill_name": "Get Stone",
            "gain": _gain("stone", True),
            "requirements": {tools[0]: "lambda n: 1"},
        },
    ]
    for i, tool in enumerate(tools):
        requirements = {tools[i - 1]: "lambda n: 1"} if i else {}
        consumption = {}
        for resource in ("wood", "stone") if i else ("wood",):
            amount = draw(st.integers(1, 3))
            requirements[resource] = consumption[resource] = f"lambda n: {amount}"
        skills.append(
            {
                "skill_name": f"Make {tool}",
                "gain": _gain(tool, False),
                "requirements": requirements,
                "consumption": consumption,
            }
        )
    return _kb(skills)
