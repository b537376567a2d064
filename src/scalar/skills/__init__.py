"""Skill specs as data: pydantic schema, the count-expression parser, and KB files.

The compiled, jittable form lives in :mod:`scalar.skills.compile` and is not
imported here, so the planner and the CLI can use specs without importing jax.
"""

from scalar.skills.expressions import CountExpr, ExpressionError, parse_count_expr
from scalar.skills.kb import (
    KBError,
    Problem,
    bundled_kb_path,
    kb_problems,
    kb_to_json,
    load_bundled_kb,
    load_kb,
    parse_kb,
    tutorial_text,
)
from scalar.skills.schema import (
    SCHEMA_VERSION,
    Condition,
    DenseReward,
    GainSpec,
    KnowledgeBase,
    RewardSpec,
    SkillSpec,
    kb_json_schema,
    reward_of,
    skill_json_schema,
    termination_of,
)

__all__ = [
    "SCHEMA_VERSION",
    "Condition",
    "CountExpr",
    "DenseReward",
    "ExpressionError",
    "GainSpec",
    "KBError",
    "KnowledgeBase",
    "Problem",
    "RewardSpec",
    "SkillSpec",
    "bundled_kb_path",
    "kb_json_schema",
    "kb_problems",
    "kb_to_json",
    "load_bundled_kb",
    "load_kb",
    "parse_count_expr",
    "parse_kb",
    "reward_of",
    "skill_json_schema",
    "termination_of",
    "tutorial_text",
]
