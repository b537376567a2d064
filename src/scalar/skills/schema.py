"""Pydantic models of skill specs and knowledge bases (the JSON of the paper's prompts).

A skill is the Phase 1-2 JSON of Appendix E (``skill_name``, ``description``,
``gain``, ``requirements``, ``consumption``, ``ephemeral``) plus two optional
fields that make its termination and reward data instead of generated code
(``termination``, ``reward``). Count expressions are parsed by
:mod:`scalar.skills.expressions`; factor names are checked against the env's
registry by :mod:`scalar.skills.kb`, because that needs the env.

Semantics of a count n (the skill's parameter, e.g. Get Wood(n)):
requirements(n) must hold before the skill runs, consumption(n) is used up,
and each gain key ends at least at gain(n) -- so Get Wood(5) means "until the
inventory holds 5 wood", as the paper's Phase 3b termination does.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    StrictBool,
    StrictStr,
    WithJsonSchema,
    field_validator,
)

from scalar.skills.expressions import (
    EXPRESSION_PATTERN,
    MAX_EXPRESSION_LENGTH,
    CountExpr,
    parse_count_expr,
)

SCHEMA_VERSION = 1
"""Version of the KB file format written by this code."""

MAX_CONJUNCTS = 4
"""Most termination conditions one skill may have (a fixed width of the SkillTable)."""

MAX_DENSE_COEFFICIENT = 0.01
"""Phase 3a: the dense shaping factor is scaled by a coefficient of at most 0.01."""

DEFAULT_HEALTH_PENALTY = 0.1
"""Reward subtracted per point of health lost, and paid per point regained, unless a
skill sets its own."""

SurvivalNeed = Literal["food", "drink", "energy"]

NEED_NAMES: tuple[str, ...] = get_args(SurvivalNeed)
"""The survival needs, in SkillTable column order: what hunger, thirst and tiredness drain."""

SURVIVAL_NEEDS = tuple(f"intrinsic:{need}" for need in NEED_NAMES)
"""Their factors: the needs that ``reward.survival`` can weigh."""

SURVIVAL_SHAPING = 0.1
"""The survival weight failure analysis gives a skill whose agents die of a need: per
point of a need, the same as a point of health (DEFAULT_HEALTH_PENALTY)."""

SURVIVAL_DISCOUNT = 0.997
"""The discount failure analysis gives a skill whose agents die of a need (at least:
a higher one stays). Dying of a need means the skill's success lies past a wait
(Eat Plant's plant ripens 600 steps after it is planted): staying alive pays only
then, and at the run's 0.99 (a horizon of 100 steps) a death 300 steps ahead
hardly counts against a nap skipped now. 0.997 is a horizon of about 330 steps, half
the plant's wait. Measured on Eat Plant (2026-12-22, seed 0, README Results): the
same expert trained 10M frames more at 0.99 and at 0.997 (13.3% and 22.3% at 30M); a
fresh run with it from the first survival review had 7.4% at 20M (13.7% without)."""

TERMINATION_SPARSE = "termination"
"""``reward.sparse`` value meaning: reward 1 on the step the termination first holds."""

GAIN_TYPES = ("inventory", "achievement", "intrinsic", "level", "attribute")
"""Factor kinds a skill may gain or require (``closest:`` distances are not counts)."""

GainType = Literal["inventory", "achievement", "intrinsic", "level", "attribute"]

CountExpression = Annotated[
    CountExpr,
    PlainValidator(parse_count_expr),
    PlainSerializer(str, return_type=str),
    WithJsonSchema(
        {
            "type": "string",
            "pattern": EXPRESSION_PATTERN,
            "maxLength": MAX_EXPRESSION_LENGTH,
            "description": "Count as a function of n: 'lambda n: a*n + b' (a, b >= 0).",
            "examples": ["lambda n: n", "lambda n: 1", "lambda n: 2*n + 1"],
        }
    ),
]

FactorName = Annotated[
    str,
    Field(min_length=1, max_length=64, pattern=r"^[a-z_]+(?::[A-Za-z0-9_]+)?$"),
]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GainSpec(_Spec):
    """One entry of ``gain``: what the skill makes true, as a count of n."""

    type: GainType
    expression: CountExpression
    description: StrictStr = ""


class Condition(_Spec):
    """One termination conjunct: ``z[factor] op target(n)``."""

    factor: FactorName
    op: Literal["ge", "le", "eq"] = "ge"
    """ge: at least (inventory, achievements, levels, kills); le: at most (closest distance)."""
    target: CountExpression


class DenseReward(_Spec):
    """Optional shaping: ``coefficient * progress(factor)``, switched off once sparse fires."""

    factor: FactorName
    coefficient: float = Field(gt=0, le=MAX_DENSE_COEFFICIENT, allow_inf_nan=False)


class RewardSpec(_Spec):
    """Reward as data: sparse progress + (sparse == 0) * dense - health penalty
    + survival * the needs restored - survival_drain * the needs drained."""

    sparse: FactorName
    """A factor whose per-step progress is the sparse reward, or ``termination``."""
    dense: DenseReward | None = None
    health_penalty: float = Field(default=DEFAULT_HEALTH_PENALTY, ge=0, le=1, allow_inf_nan=False)
    """Reward lost per point of ``intrinsic:health`` lost, and paid per point regained (a
    run's ``health_regain``, on by default): a death costs what health was left, and
    recovering after a fight pays back what it cost, so living on is never worth less
    than dying now."""
    survival: float = Field(default=0.0, ge=0, le=1, allow_inf_nan=False)
    """Reward per point of a weighed need restored in a step: eating, drinking or
    sleeping pays at once. 0, the default, leaves the needs out; failure analysis sets
    SURVIVAL_SHAPING when the skill's agents die of a need."""
    survival_drain: float | None = Field(default=None, ge=0, le=1, allow_inf_nan=False)
    """Reward lost per point of a weighed need drained. None (absent): ``survival``, so
    the term is the needs' net change; failure analysis writes 0, paying for restoring
    only. Charging the drain taught Eat Plant's agents to sleep (food drains more
    slowly asleep) where zombies killed them."""
    survival_needs: tuple[SurvivalNeed, ...] | None = Field(default=None, min_length=1)
    """Which needs ``survival`` weighs; None (absent): all three. Failure analysis names
    the need its agents died of, one more per review: paying for every need at once
    teaches an agent to sleep whenever a point of energy is to be had, where zombies
    kill it."""
    discount: float | None = Field(default=None, ge=0.9, lt=1, allow_inf_nan=False)
    """The least discount (gamma) of the steps the skill acts, in their returns and
    advantages: a run whose ``ppo.gamma`` is higher keeps its own. None (absent): the
    run's. Failure analysis raises it to SURVIVAL_DISCOUNT with the survival weight: a
    skill that must outlive a wait needs a horizon as long as the wait."""

    @field_validator("survival_needs")
    @classmethod
    def _distinct_needs(cls, value):
        if value is not None and len(set(value)) != len(value):
            raise ValueError("survival_needs names a need twice")
        return value

    def drain(self) -> float:
        """What a point drained costs: ``survival_drain``, or ``survival`` when absent."""
        return self.survival if self.survival_drain is None else self.survival_drain

    def weighed_needs(self) -> tuple[str, ...]:
        """The needs ``survival`` weighs, in NEED_NAMES order."""
        named = NEED_NAMES if self.survival_needs is None else self.survival_needs
        return tuple(need for need in NEED_NAMES if need in named)


class SkillSpec(_Spec):
    """A STRIPS-like operator with counts: Phase 1-2 JSON plus termination and reward data."""

    skill_name: StrictStr = Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9][\w '\-]*$")
    description: StrictStr = Field(default="", max_length=4000)
    gain: dict[FactorName, GainSpec] = Field(min_length=1)
    requirements: dict[FactorName, CountExpression] = Field(default_factory=dict)
    consumption: dict[FactorName, CountExpression] = Field(default_factory=dict)
    ephemeral: StrictBool = False
    """True when the gain is a placement or proximity (e.g. a table next to the agent)."""
    termination: tuple[Condition, ...] | None = Field(
        default=None, min_length=1, max_length=MAX_CONJUNCTS
    )
    """All must hold; None derives ``primary_gain >= gain(n)``."""
    reward: RewardSpec | None = None
    """None derives a sparse reward on the primary gain (on termination if ephemeral)."""

    @property
    def primary_gain(self) -> str:
        """The gain key the skill is for: the first one listed."""
        return next(iter(self.gain))


class KnowledgeBase(_Spec):
    """A KB file: the tutorial it was made from, its skills, and a schema version."""

    schema_version: Literal[1]
    env: Literal["classic", "craftax"]
    tutorial: StrictStr = Field(min_length=1)
    """Reference to the tutorial text, e.g. ``tutorials/classic.md`` in scalar/data."""
    provenance: StrictStr = Field(min_length=1)
    """Who wrote the skills, e.g. an LLM run id or "hand-written"."""
    goals: tuple[StrictStr, ...] = ()
    """Goals the KB is meant to reach; ``scalar kb validate`` checks each is reachable."""
    skills: tuple[SkillSpec, ...] = Field(min_length=1)

    @field_validator("skills")
    @classmethod
    def _unique_names(cls, skills: tuple[SkillSpec, ...]) -> tuple[SkillSpec, ...]:
        seen: dict[str, int] = {}
        for i, skill in enumerate(skills):
            if skill.skill_name in seen:
                raise ValueError(
                    f"duplicate skill_name {skill.skill_name!r} at skills[{seen[skill.skill_name]}]"
                    f" and skills[{i}]"
                )
            seen[skill.skill_name] = i
        return skills

    def skill(self, name: str) -> SkillSpec:
        for skill in self.skills:
            if skill.skill_name == name:
                return skill
        raise KeyError(f"no skill named {name!r} in the KB")

    def with_skills(self, names: list[str] | tuple[str, ...]) -> KnowledgeBase:
        """The same KB restricted to the named skills, in KB order (e.g. validated ones)."""
        keep = set(names)
        return self.model_copy(
            update={"skills": tuple(s for s in self.skills if s.skill_name in keep)}
        )


def termination_of(spec: SkillSpec) -> tuple[Condition, ...]:
    """The skill's termination: its own, or ``primary_gain >= gain(n)`` (Phase 3b)."""
    if spec.termination is not None:
        return spec.termination
    primary = spec.primary_gain
    return (Condition(factor=primary, op="ge", target=spec.gain[primary].expression),)


def reward_of(spec: SkillSpec) -> RewardSpec:
    """The skill's reward: its own, or sparse progress of the primary gain (Phase 3a).

    Ephemeral skills default to the termination edge, because their gain (a
    placement) is often an achievement that only fires once per episode.
    """
    if spec.reward is not None:
        return spec.reward
    return RewardSpec(sparse=TERMINATION_SPARSE if spec.ephemeral else spec.primary_gain)


def reward_only_change(old: SkillSpec, new: SkillSpec) -> bool:
    """True when ``new`` differs from ``old`` in its reward alone: the operator (gain,
    requirements, consumption, termination) is the same, so an expert trained on
    ``old`` is a fair start for ``new`` and the plan does not change."""
    return old != new and old.model_copy(update={"reward": None}) == new.model_copy(
        update={"reward": None}
    )


def shaped_for_survival(spec: SkillSpec, need: str | None = None) -> SkillSpec:
    """``spec`` whose reward pays for ``need`` (``reward.survival`` at least
    SURVIVAL_SHAPING) over a horizon of the wait (``reward.discount`` at least
    SURVIVAL_DISCOUNT): what failure analysis makes of a skill whose agents die of it.

    An unshaped skill is shaped for that need alone (``need=None``: all three); a shaped
    one adds it to the needs it weighs. ``spec`` itself when it already pays for it
    with that discount.
    """
    reward = reward_of(spec)
    if need is not None and need not in NEED_NAMES:
        raise ValueError(f"unknown survival need {need!r} (one of {', '.join(NEED_NAMES)})")
    discount = max(reward.discount or 0.0, SURVIVAL_DISCOUNT)
    if reward.survival < SURVIVAL_SHAPING:
        needs = None if need is None else (need,)
    elif need is None or need in reward.weighed_needs():
        needs = reward.survival_needs  # paid for already: the discount alone may rise
    else:
        needs = tuple(n for n in NEED_NAMES if n in (*reward.weighed_needs(), need))
    needs = None if needs == NEED_NAMES else needs
    update = {
        "survival": max(reward.survival, SURVIVAL_SHAPING),
        "survival_needs": needs,
        "survival_drain": 0.0 if reward.survival < SURVIVAL_SHAPING else reward.survival_drain,
        "discount": discount,
    }
    revised = reward.model_copy(update=update)
    return spec if revised == reward else spec.model_copy(update={"reward": revised})


def survival_text(reward: RewardSpec) -> str:
    """``reward``'s survival term in one token: ``0``, ``0.1`` (all needs), ``0.1 drink``,
    with ``-0.1`` after it when the drain is charged (``0.1-0.1 food``: net change)."""
    if reward.survival == 0 and reward.drain() == 0:
        return "0"
    text = f"{reward.survival:g}" + (f"-{reward.drain():g}" if reward.drain() else "")
    return text if reward.survival_needs is None else f"{text} {'+'.join(reward.weighed_needs())}"


def skill_json_schema(factor_names: list[str] | None = None) -> dict[str, Any]:
    """JSON Schema of one skill, for LLM structured output.

    With ``factor_names`` (e.g. a registry's names) the keys of ``gain``,
    ``requirements`` and ``consumption`` are restricted to that list.
    """
    schema = SkillSpec.model_json_schema()
    if factor_names is not None:
        names = sorted(factor_names)
        for field in ("gain", "requirements", "consumption"):
            schema["properties"][field]["propertyNames"] = {"enum": names}
    return schema


def kb_json_schema() -> dict[str, Any]:
    """JSON Schema of a whole KB file."""
    return KnowledgeBase.model_json_schema()
