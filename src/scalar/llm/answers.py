"""Pydantic models of what the model answers in each phase: data, never code.

Every answer is parsed with these models (count expressions by the whitelisted
parser of :mod:`scalar.skills.expressions`, factor names by pattern). Anything that
looks like code in a data field is refused up front with a message that tells the
model to answer with data, so the repair turn says what is wrong in plain words.
Nothing here, or anywhere in scalar, evaluates what the model writes.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    StrictStr,
    model_validator,
)

from scalar.skills.schema import (
    MAX_CONJUNCTS,
    Condition,
    CountExpression,
    FactorName,
    GainSpec,
    RewardSpec,
)

TEXT_FIELDS = frozenset({"description", "failure_analysis", "skill_name"})
"""Fields of free text (names are pattern-checked), where "return" is a word, not code."""

_CODE_RE = re.compile(
    r"\b(?:def|import|return|exec|eval|compile|open|getattr|globals|subprocess)\b"
    r"|__|jnp\.|np\.|jax\.|\blambda\s+(?!n\s*:)|\bz\s*\[|\bz\.",
)

SkillName = Annotated[
    StrictStr, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9][\w '\-]*$")
]


def code_in(value: Any, path: str = "") -> tuple[str, str] | None:
    """(path, text) of the first string outside TEXT_FIELDS that looks like code, or None."""
    if isinstance(value, str):
        return (path or "(top level)", value) if _CODE_RE.search(value) else None
    if isinstance(value, dict):
        for key, item in value.items():
            if str(key) in TEXT_FIELDS:
                continue
            where = f"{path}.{key}" if path else str(key)
            found = code_in(str(key), where) or code_in(item, where)
            if found is not None:
                return found
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            found = code_in(item, f"{path}[{i}]")
            if found is not None:
                return found
    return None


class _DataAnswer(BaseModel):
    """Base of every answer: refuses code before any field is parsed."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _no_code(cls, data: Any) -> Any:
        found = code_in(data)
        if found is not None:
            where, text = found
            snippet = text if len(text) <= 80 else text[:77] + "..."
            raise ValueError(
                f"{where} looks like code ({snippet!r}). Answer with data only: factor names, "
                f"'ge'/'le'/'eq', numbers, and count expressions 'lambda n: a*n + b'. "
                f"Code is never run."
            )
        return data


class ExtractedSkill(_DataAnswer):
    """Phase 1: one skill's name, description and gain (no requirements yet)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    skill_name: SkillName
    description: StrictStr = Field(default="", max_length=4000)
    gain: dict[FactorName, GainSpec] = Field(min_length=1)
    floor_availability: list[Annotated[int, Field(ge=0, le=16)]] = Field(default_factory=list)
    """Craftax: the floors the skill can be done on (empty: the overworld)."""


class ExtractionAnswer(_DataAnswer):
    """Phase 1 answer: the skill list (other top-level keys are ignored)."""

    skills: list[ExtractedSkill] = Field(min_length=1)


class RequirementsAnswer(_DataAnswer):
    """Phase 2 answer for one skill (an echoed description or gain is ignored)."""

    skill_name: StrictStr
    requirements: dict[FactorName, CountExpression] = Field(default_factory=dict)
    consumption: dict[FactorName, CountExpression] = Field(default_factory=dict)
    ephemeral: StrictBool = False


class RewardAnswer(_DataAnswer):
    """Phase 3 answer for one skill: termination and reward as data."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    skill_name: StrictStr | None = None
    """Optional echo of the skill's name (checked when given)."""
    termination: tuple[Condition, ...] = Field(min_length=1, max_length=MAX_CONJUNCTS)
    reward: RewardSpec


def _gain_expression(value: Any) -> Any:
    """Accept a bare count expression or a copied gain object ``{"expression": ...}``."""
    if isinstance(value, dict) and "expression" in value:
        return value["expression"]
    return value


GainUpdate = Annotated[CountExpression, BeforeValidator(_gain_expression)]


class SuccessAnswer(_DataAnswer):
    """Success analysis: the corrected maps (None: leave that map unchanged)."""

    skill_name: StrictStr
    updated_requirements: dict[FactorName, CountExpression] | None = None
    updated_consumption: dict[FactorName, CountExpression] | None = None
    updated_gain: dict[FactorName, GainUpdate] | None = None


class FailureAnswer(SuccessAnswer):
    """Failure analysis: the cause and the prerequisites to add."""

    failure_analysis: StrictStr = ""
    suggested_prerequisites: list[FactorName] = Field(default_factory=list)
    learn_survival: StrictBool = False
    """The agents die of a need: reward the skill for keeping that need up
    (``reward.survival``, for the need the recorded deaths point to), so that it learns
    to eat, drink or sleep while it runs."""
