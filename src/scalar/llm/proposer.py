"""LLM operator proposal (paper §3.1, Appendix E): tutorial -> checked, validated KB.

Phase 1 extracts skills (name, description, gain). Phase 2 asks, one call per skill
with the whole list as context, for requirements, consumption and ephemerality; for
Craftax a floor analysis comes first (Appendix E, "Adaptations for Full Craftax").
Feasibility and novelty filtering (:func:`scalar.planner.validate_skills`) then drops
skills before Phase 3, which asks for termination and reward as data in our factor
language. Every Phase 3 answer must pass :func:`scalar.llm.checks.check_skill` on real
env states; a failure goes back to the model for a bounded number of repairs. Bad
model output never crashes the run: the skill is discarded with its reason. Only a
failed Phase 1 is an error, since nothing can be built without it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from scalar.llm import context
from scalar.llm.answers import ExtractedSkill, ExtractionAnswer, RequirementsAnswer, RewardAnswer
from scalar.llm.base import LLMError, Message, OutputInvalid
from scalar.llm.templates import load_template
from scalar.planner.operators import initial_state
from scalar.planner.validate import validate_skills
from scalar.skills.kb import kb_to_json, parse_kb, skill_problems
from scalar.skills.schema import (
    DEFAULT_HEALTH_PENALTY,
    MAX_CONJUNCTS,
    MAX_DENSE_COEFFICIENT,
    SCHEMA_VERSION,
    KnowledgeBase,
    SkillSpec,
)
from scalar.symbolic.registry import FactorRegistry, get_registry

if TYPE_CHECKING:
    from scalar.llm.checks import ProbeStates
    from scalar.llm.client import LLMClient

MAX_PROPOSED_SKILLS = 64
"""Most skills Phase 1 may return: the rows of a default SkillTable."""

EXTRACT_MAX_TOKENS = 16_000
"""Output room for Phase 1 (a few dozen skills of JSON, plus any reasoning)."""

SKILL_MAX_TOKENS = 8_000
"""Output room for each per-skill call (Phases 2 and 3, the floor analysis)."""

PHASE_EXTRACT = "phase1_extract"
PHASE_FLOORS = "phase2_floors"
PHASE_REQUIREMENTS = "phase2_requirements"
PHASE_VALIDATION = "validation"
PHASE_REWARD = "phase3_reward"

Progress = Callable[[str], None]


class ProposalError(LLMError):
    """Proposal produced nothing usable (Phase 1 failed, or every skill was discarded)."""

    def __init__(self, message: str, report: ProposalReport | None = None) -> None:
        super().__init__(message)
        self.report = report


@dataclass(frozen=True)
class DiscardedSkill:
    skill: str
    phase: str
    """Where it was dropped: phase2_requirements, validation or phase3_reward."""
    reason: str
    attempts: tuple[str, ...] = ()
    """The validation error of each attempt, when the model's output was invalid."""


@dataclass(frozen=True)
class ProposalReport:
    """What happened: the model, templates, skills kept and dropped, and LLM usage."""

    env: str
    model: str
    date: str
    templates: dict[str, str]
    """Role -> template id (``phase1_extract.v1``...)."""
    kept: tuple[str, ...]
    discarded: tuple[DiscardedSkill, ...]
    goals: tuple[str, ...] = ()
    """Bundled goals the proposed KB can reach."""
    usage: dict[str, Any] = field(default_factory=dict)
    """``client.usage``: per-phase calls, tokens and cost, network calls, total cost."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ProposalResult:
    kb: KnowledgeBase
    report: ProposalReport


def _model_name(client: LLMClient) -> str:
    provider = getattr(client, "provider", None)
    name, model = getattr(provider, "name", "llm"), getattr(provider, "model", "unknown")
    return f"{name}:{model}"


def _same_name(a: str, b: str) -> bool:
    return " ".join(a.lower().split()) == " ".join(b.lower().split())


def _as_check(check: Callable[[Any], None]) -> Callable[[Any], None]:
    """A check whose unexpected errors become ValueErrors (a repair turn), never a crash."""

    def guarded(value: Any) -> None:
        try:
            check(value)
        except ValueError:
            raise
        except Exception as error:  # e.g. a KeyError from an odd name: report, do not crash
            raise ValueError(
                f"the answer could not be checked: {type(error).__name__}: {error}"
            ) from error

    return guarded


def _draft_spec(draft: ExtractedSkill) -> SkillSpec:
    return SkillSpec(skill_name=draft.skill_name, description=draft.description, gain=draft.gain)


def _problem_text(spec: SkillSpec, registry: FactorRegistry, path: str) -> list[str]:
    return [str(p) for p in skill_problems(spec, registry, path) if p.severity == "error"]


@dataclass
class _Run:
    """One pipeline run: the client, env, templates used, and the skills dropped so far."""

    client: LLMClient
    registry: FactorRegistry
    tutorial: str
    max_repairs: int
    progress: Progress
    probe: ProbeStates | None = None
    templates: dict[str, str] = field(default_factory=dict)
    discarded: list[DiscardedSkill] = field(default_factory=list)

    @property
    def env(self) -> str:
        return self.registry.env_name

    def prompt(self, role: str, name: str, **values: object) -> list[Message]:
        template = load_template(name)
        self.templates[role] = template.id
        return [Message("user", template.fill(values))]

    def drop(self, skill: str, phase: str, reason: str, attempts: Sequence[str] = ()) -> None:
        self.discarded.append(DiscardedSkill(skill, phase, reason, tuple(attempts)))
        self.progress(f"  discarded {skill!r} ({phase}): {reason}")

    # ---------------------------------------------------------------- Phase 1

    def extract(self) -> list[ExtractedSkill]:
        """Phase 1; OutputInvalid here is a ProposalError (nothing to build on)."""
        messages = self.prompt(
            PHASE_EXTRACT,
            "phase1_extract",
            env_title=context.env_title(self.registry),
            state_space=context.state_space_text(self.registry),
            tutorial=self.tutorial,
            **context.phase1_env_notes(self.registry),
        )
        self.progress("phase 1: extracting skills from the tutorial")
        try:
            answer = self.client.structured(
                messages,
                ExtractionAnswer,
                phase=PHASE_EXTRACT,
                check=_as_check(self._check_extraction),
                max_repairs=self.max_repairs,
                max_tokens=EXTRACT_MAX_TOKENS,
            )
        except OutputInvalid as error:
            raise ProposalError(f"phase 1 (skill extraction) failed: {error}") from error
        self.progress(f"phase 1: {len(answer.skills)} skills")
        return answer.skills

    def _check_extraction(self, answer: ExtractionAnswer) -> None:
        if len(answer.skills) > MAX_PROPOSED_SKILLS:
            raise ValueError(f"{len(answer.skills)} skills; give at most {MAX_PROPOSED_SKILLS}")
        problems, seen = [], set()
        for i, draft in enumerate(answer.skills):
            key = draft.skill_name.lower()
            if key in seen:
                problems.append(f"skills[{i}].skill_name: duplicate name {draft.skill_name!r}")
            seen.add(key)
            problems += _problem_text(_draft_spec(draft), self.registry, f"skills[{i}]")
        if problems:
            raise ValueError("; ".join(problems))

    # ---------------------------------------------------------------- Phase 2

    def requirements(
        self, draft: ExtractedSkill, drafts: Sequence[ExtractedSkill]
    ) -> SkillSpec | None:
        """Phase 2 for one skill (with the floor analysis on Craftax); None if discarded."""
        library = json.dumps(
            [d.model_dump(mode="json", exclude_defaults=True) for d in drafts], indent=2
        )
        shown = draft.model_dump(mode="json", exclude_defaults=True)
        if self.env == "craftax":  # the floor analysis reads it, even when empty
            shown["floor_availability"] = draft.floor_availability
        current = json.dumps(shown, indent=2)
        values: dict[str, object] = dict(
            all_skills=library,
            current_skill=current,
            tutorial=self.tutorial,
            amount_rules=context.amount_rules(self.registry),
        )
        if self.env == "craftax":
            floors = self.prompt(
                PHASE_FLOORS, "phase2_floors_craftax", skill=current, tutorial=self.tutorial
            )
            analysis = self.client.text(
                floors, phase=PHASE_FLOORS, max_tokens=SKILL_MAX_TOKENS
            ).strip()
            values["floor_analysis"] = analysis or "(the floor analysis gave no answer)"
            messages = self.prompt(PHASE_REQUIREMENTS, "phase2_requirements_craftax", **values)
        else:
            values["env_title"] = context.env_title(self.registry)
            messages = self.prompt(PHASE_REQUIREMENTS, "phase2_requirements", **values)
        known = {k for d in drafts for k in d.gain} | set(initial_state(self.registry))
        check = _as_check(lambda answer: self._merge_requirements(draft, answer, known))
        try:
            answer = self.client.structured(
                messages,
                RequirementsAnswer,
                phase=PHASE_REQUIREMENTS,
                check=check,
                max_repairs=self.max_repairs,
                max_tokens=SKILL_MAX_TOKENS,
            )
        except OutputInvalid as error:
            self.drop(draft.skill_name, PHASE_REQUIREMENTS, str(error), error.attempts)
            return None
        return self._merge_requirements(draft, answer, known)

    def _merge_requirements(
        self, draft: ExtractedSkill, answer: RequirementsAnswer, known: set[str]
    ) -> SkillSpec:
        """The Phase 1 draft with Phase 2's counts; ValueError for the model to repair."""
        if not _same_name(answer.skill_name, draft.skill_name):
            raise ValueError(
                f"skill_name must stay {draft.skill_name!r}, got {answer.skill_name!r}"
            )
        unknown = sorted(k for k in {*answer.requirements, *answer.consumption} if k not in known)
        if unknown:
            raise ValueError(
                f"not a gain key of any skill in the library: {', '.join(unknown)} "
                f"(use keys from the skills' gains: {', '.join(sorted(known))})"
            )
        spec = _draft_spec(draft).model_copy(
            update={
                "requirements": answer.requirements,
                "consumption": answer.consumption,
                "ephemeral": answer.ephemeral,
            }
        )
        spec = SkillSpec.model_validate(spec.model_dump(mode="json"))
        problems = _problem_text(spec, self.registry, "answer")
        if problems:
            raise ValueError("; ".join(problems))
        return spec

    # ---------------------------------------------------------------- validation

    def validate(self, specs: list[SkillSpec]) -> list[SkillSpec]:
        """Feasibility and novelty (§3.1); the rest are discarded with the planner's reason."""
        if not specs:
            return []
        draft_kb = _kb(self.env, "validation", "draft", specs)
        result = validate_skills(draft_kb, self.registry)
        for item in result.discarded:
            self.drop(item.skill, PHASE_VALIDATION, item.reason)
        kept = set(result.accepted)
        return [s for s in specs if s.skill_name in kept]

    # ---------------------------------------------------------------- Phase 3

    def reward(self, spec: SkillSpec) -> SkillSpec | None:
        """Phase 3 for one skill, checked on real env states; None if discarded."""
        from scalar.llm.checks import check_skill, probe_states

        if self.probe is None:
            self.progress(f"building probe states for {self.env} (real resets + random steps)")
            self.probe = probe_states(self.env)
        probe = self.probe
        messages = self.prompt(
            PHASE_REWARD,
            "phase3_reward",
            env_title=context.env_title(self.registry),
            state_space=context.state_space_text(self.registry),
            distances=context.distance_text(self.registry),
            skill=json.dumps(context.skill_summary(spec), indent=2),
            max_conditions=MAX_CONJUNCTS,
            max_coefficient=MAX_DENSE_COEFFICIENT,
            health_penalty=DEFAULT_HEALTH_PENALTY,
        )

        def with_reward(answer: RewardAnswer) -> SkillSpec:
            if answer.skill_name is not None and not _same_name(answer.skill_name, spec.skill_name):
                raise ValueError(
                    f"this answer is for {spec.skill_name!r}, not {answer.skill_name!r}"
                )
            update = {"termination": answer.termination, "reward": answer.reward}
            return SkillSpec.model_validate(spec.model_copy(update=update).model_dump(mode="json"))

        check = _as_check(lambda answer: check_skill(with_reward(answer), self.registry, probe))
        try:
            answer = self.client.structured(
                messages,
                RewardAnswer,
                phase=PHASE_REWARD,
                check=check,
                max_repairs=self.max_repairs,
                max_tokens=SKILL_MAX_TOKENS,
            )
        except OutputInvalid as error:
            self.drop(spec.skill_name, PHASE_REWARD, str(error), error.attempts)
            return None
        return with_reward(answer)


def _kb(
    env: str, tutorial: str, provenance: str, specs: Sequence[SkillSpec], goals: Sequence[str] = ()
) -> KnowledgeBase:
    return KnowledgeBase(
        schema_version=SCHEMA_VERSION,
        env=env,
        tutorial=tutorial,
        provenance=provenance,
        goals=tuple(goals),
        skills=tuple(specs),
    )


def reachable_goals(kb: KnowledgeBase, candidates: Sequence[str]) -> tuple[str, ...]:
    """The goals among ``candidates`` that the planner can reach with ``kb``."""
    from scalar.planner import GoalError, PlanningError, parse_goal, plan

    registry = get_registry(kb.env)
    kept = []
    for goal in candidates:
        try:
            plan(kb, parse_goal(goal, kb, registry), registry=registry)
        except (GoalError, PlanningError):
            continue
        kept.append(goal)
    return tuple(kept)


def propose_kb(
    client: LLMClient,
    env: str,
    tutorial: str,
    *,
    max_repairs: int = 2,
    progress: Progress | None = None,
    probe: ProbeStates | None = None,
    tutorial_ref: str | None = None,
) -> ProposalResult:
    """Run Phases 1-3 with checks and validation; the KB passes :func:`parse_kb`.

    ``probe`` (real env states for the checks) is built on first use when not given.
    ``tutorial_ref`` is what the KB's ``tutorial`` field records (default: the bundled
    tutorial of ``env``). Raises ProposalError when Phase 1 fails or no skill survives;
    errors of the LLM layer other than invalid output (budget, offline miss, provider
    failure) propagate, since retrying cannot fix them here.
    """
    run = _Run(
        client, get_registry(env), tutorial, max_repairs, progress or (lambda _: None), probe
    )
    drafts = run.extract()
    specs = []
    for i, draft in enumerate(drafts):
        run.progress(f"phase 2 [{i + 1}/{len(drafts)}]: {draft.skill_name}")
        if (spec := run.requirements(draft, drafts)) is not None:
            specs.append(spec)
    specs = run.validate(specs)
    rewarded = []
    for i, spec in enumerate(specs):
        run.progress(f"phase 3 [{i + 1}/{len(specs)}]: {spec.skill_name}")
        if (done := run.reward(spec)) is not None:
            rewarded.append(done)
    specs = run.validate(rewarded)
    return _finish(run, specs, tutorial_ref or f"tutorials/{env}.md")


def _finish(run: _Run, specs: list[SkillSpec], tutorial_ref: str) -> ProposalResult:
    """The KB (provenance names model, templates and date) and the report."""
    from scalar.skills.kb import load_bundled_kb

    date = datetime.now(UTC).date().isoformat()
    model = _model_name(run.client)
    report = ProposalReport(
        env=run.env,
        model=model,
        date=date,
        templates=dict(run.templates),
        kept=tuple(s.skill_name for s in specs),
        discarded=tuple(run.discarded),
        usage=dict(getattr(run.client, "usage", {}) or {}),
    )
    if not specs:
        raise ProposalError("no proposed skill survived the checks and validation", report)
    templates = ", ".join(sorted(set(run.templates.values())))
    provenance = (
        f"LLM-proposed by {model} on {date} (scalar kb propose; prompt templates {templates}); "
        f"{len(specs)} skills kept, {len(run.discarded)} discarded (see the report)"
    )
    kb = _kb(run.env, tutorial_ref, provenance, specs)
    goals = reachable_goals(kb, load_bundled_kb(run.env).goals)
    kb = parse_kb(json.loads(kb_to_json(kb.model_copy(update={"goals": goals}))), "proposed KB")
    return ProposalResult(kb=kb, report=replace(report, goals=goals))
