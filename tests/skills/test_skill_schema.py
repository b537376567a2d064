"""Skill and KB schema: round trips, derived termination/reward, JSON Schema export."""

from __future__ import annotations

import json
import re

from scalar.skills import (
    Condition,
    KnowledgeBase,
    SkillSpec,
    kb_json_schema,
    kb_to_json,
    load_bundled_kb,
    parse_kb,
    reward_of,
    skill_json_schema,
    termination_of,
)
from scalar.skills.expressions import CountExpr
from scalar.skills.schema import DEFAULT_HEALTH_PENALTY, TERMINATION_SPARSE
from scalar.symbolic.registry import get_registry

PHASE2_JSON = """
{
  "skill_name": "Make Wood Pickaxe",
  "description": "Craft a wood pickaxe at a table.",
  "requirements": {"wood": "lambda n: 1*n + 0", "achievement:PLACE_TABLE": "lambda n: 0*n + 1"},
  "consumption": {"wood": "lambda n: 1*n + 0"},
  "gain": {"wood_pickaxe": {"type": "inventory", "expression": "lambda n: 1", "description": "tool"}},
  "ephemeral": false
}
"""


def test_phase2_output_parses_as_a_skill() -> None:
    spec = SkillSpec.model_validate_json(PHASE2_JSON)
    assert spec.requirements["wood"] == CountExpr.linear(1, 0)
    assert spec.requirements["achievement:PLACE_TABLE"] == CountExpr.constant(1)
    assert spec.primary_gain == "wood_pickaxe"
    dumped = json.loads(spec.model_dump_json())
    assert dumped["requirements"] == {
        "wood": "lambda n: n",
        "achievement:PLACE_TABLE": "lambda n: 1",
    }


def test_phase1_output_without_requirements_parses() -> None:
    spec = SkillSpec.model_validate(
        {
            "skill_name": "Collect Wood",
            "description": "chop",
            "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
        }
    )
    assert spec.requirements == {} and spec.consumption == {} and spec.ephemeral is False


def test_default_termination_and_reward() -> None:
    spec = SkillSpec.model_validate_json(PHASE2_JSON)
    assert termination_of(spec) == (
        Condition(factor="wood_pickaxe", op="ge", target=CountExpr.constant(1)),
    )
    reward = reward_of(spec)
    assert (reward.sparse, reward.dense, reward.health_penalty) == (
        "wood_pickaxe",
        None,
        DEFAULT_HEALTH_PENALTY,
    )
    placement = spec.model_copy(update={"ephemeral": True})
    assert reward_of(placement).sparse == TERMINATION_SPARSE


def test_bundled_kbs_round_trip() -> None:
    for env in ("classic", "craftax"):
        kb = load_bundled_kb(env)
        again = parse_kb(json.loads(kb_to_json(kb)))
        assert again == kb


def test_with_skills_keeps_kb_order() -> None:
    kb = load_bundled_kb("classic")
    names = [s.skill_name for s in kb.skills]
    subset = kb.with_skills([names[3], names[0]])
    assert [s.skill_name for s in subset.skills] == [names[0], names[3]]
    assert isinstance(subset, KnowledgeBase)


def test_json_schema_export() -> None:
    schema = kb_json_schema()
    assert set(schema["required"]) >= {"schema_version", "env", "tutorial", "provenance", "skills"}
    text = json.dumps(schema)
    assert "lambda" in text and '"pattern"' in text
    skill = skill_json_schema()
    values = next(iter(skill["properties"]["requirements"]["patternProperties"].values()))
    assert values["type"] == "string"
    assert re.match(values["pattern"], "lambda n: 2*n + 1")
    assert not re.match(values["pattern"], "lambda n: n**2")


def test_json_schema_restricts_keys_to_registry() -> None:
    registry = get_registry("classic")
    names = [f.name for f in registry.factors if f.kind != "closest"]
    skill = skill_json_schema(names)
    for field in ("gain", "requirements", "consumption"):
        allowed = skill["properties"][field]["propertyNames"]["enum"]
        assert "wood" in allowed and "achievement:COLLECT_DIAMOND" in allowed
        assert "closest:TREE" not in allowed and "pickaxe" not in allowed
