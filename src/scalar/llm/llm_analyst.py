"""The LLM analyst (paper §3.4, Appendix E "Trajectory Analysis") behind the Analyst seam.

Success evidence asks the model to correct amounts that the recorded runs disprove;
failure evidence asks for missing prerequisites. The answer is data (pydantic, count
expressions through the whitelisted parser), and every proposal goes through
:func:`scalar.analysis.revision.apply_rules`, so the model cannot drop a tool without
proof or add a prerequisite no skill provides. ``updated_gain`` may only change the
amounts of keys the skill already gains. Any LLM failure returns None (the skill is
kept as it is) with the reason in ``last_error``: analysis never crashes training.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from scalar.analysis.attribution import Attribution
from scalar.analysis.revision import Evidence, Revision, apply_rules, provided_gains
from scalar.analysis.symbolic_analyst import (
    SURVIVAL_REVIEWS,
    SymbolicAnalyst,
    also_exhausted,
    death_need,
    discount_text,
    exhausted,
    failure_summary,
)
from scalar.analysis.trajectory import render_many
from scalar.llm import context
from scalar.llm.answers import FailureAnswer, SuccessAnswer
from scalar.llm.base import LLMError, Message
from scalar.llm.templates import load_template
from scalar.skills.expressions import CountExpr
from scalar.skills.kb import skill_problems
from scalar.skills.schema import (
    GainSpec,
    KnowledgeBase,
    SkillSpec,
    reward_of,
    shaped_for_survival,
    survival_text,
)
from scalar.symbolic.registry import FactorRegistry

if TYPE_CHECKING:
    from scalar.llm.client import LLMClient

MAX_EXECUTIONS = 10
"""Runs shown per prompt (the paper analyses K = 10 successful trajectories)."""

ANALYSIS_MAX_TOKENS = 8_000
"""Output room for one analysis answer (plus any reasoning)."""


def _changes(old: Mapping[str, CountExpr], new: Mapping[str, CountExpr], field: str) -> list[str]:
    """Readable differences of one count map: added, changed and removed keys."""
    out = []
    for key in sorted({*old, *new}):
        before, after = old.get(key), new.get(key)
        if before == after:
            continue
        if before is None:
            out.append(f"{field}: added {key} {after}")
        elif after is None:
            out.append(f"{field}: removed {key} (was {before})")
        else:
            out.append(f"{field}: {key} {before} -> {after}")
    return out


def _normal(name: str) -> str:
    return " ".join(name.lower().split())


def _gain_counts(spec: SkillSpec) -> dict[str, CountExpr]:
    return {key: gain.expression for key, gain in spec.gain.items()}


class LLMAnalyst:
    """Implements :class:`scalar.analysis.revision.Analyst` with an :class:`LLMClient`."""

    name = "llm"

    def __init__(
        self,
        client: LLMClient,
        registry: FactorRegistry,
        *,
        max_repairs: int = 2,
        max_executions: int = MAX_EXECUTIONS,
        survival_needs: str = "first",
    ) -> None:
        if survival_needs not in SURVIVAL_REVIEWS:
            raise ValueError(f"survival_needs must be one of {', '.join(SURVIVAL_REVIEWS)}")
        self.survival_needs = survival_needs
        """With ``learn_survival``: the need the deaths point to, or (``exhausted``) with it
        every unpaid need the failures ended without, as the symbolic analyst has it."""
        self.client = client
        self.registry = registry
        self.max_repairs = max_repairs
        self.max_executions = max_executions
        self.last_error: str | None = None
        """Why the last review returned None because of the LLM (None when it did not)."""
        self.last_details: dict[str, Any] = {}
        """Template, raw answer and notes of the last review, also when nothing changed."""

    # ---------------------------------------------------------------- prompt

    def _values(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> dict[str, object]:
        others = [s for s in kb.skills if s.skill_name != spec.skill_name]
        values: dict[str, object] = {
            "skill": json.dumps(context.skill_summary(spec), indent=2),
            "other_skills": context.skills_json(others),
            "trajectories": render_many(
                list(evidence.executions),
                limit=self.max_executions,
                owner=Attribution(kb, spec).owner,
            )
            or "(no executions were recorded)",
        }
        if evidence.kind == "success":
            values["n"] = evidence.n
        else:
            values["success_rate"] = f"{evidence.success_rate:.1%}"
            values["known_gains"] = ", ".join(sorted(provided_gains(kb)))
            fails = [e for e in evidence.executions if not e.success]
            block = SymbolicAnalyst(self.registry).target_block(spec)
            values["failure_summary"] = failure_summary(fails, block, kb, spec.skill_name)
        return values

    def _ask(
        self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence
    ) -> tuple[str, SuccessAnswer | FailureAnswer]:
        """(template id, parsed answer); LLMError when the model gave nothing usable."""
        template = load_template(f"analysis_{evidence.kind}")
        schema = SuccessAnswer if evidence.kind == "success" else FailureAnswer

        def same_skill(answer: SuccessAnswer) -> None:
            if _normal(answer.skill_name) != _normal(spec.skill_name):
                raise ValueError(
                    f"skill_name must be {spec.skill_name!r} (the skill being analysed), "
                    f"got {answer.skill_name!r}"
                )

        messages = [Message("user", template.fill(self._values(spec, kb, evidence)))]
        answer = self.client.structured(
            messages,
            schema,
            phase=template.name,
            check=same_skill,
            max_repairs=self.max_repairs,
            max_tokens=ANALYSIS_MAX_TOKENS,
        )
        return template.id, answer

    # ---------------------------------------------------------------- proposal

    def _proposed_counts(
        self, spec: SkillSpec, answer: SuccessAnswer | FailureAnswer, n: int, notes: list[str]
    ) -> tuple[dict[str, CountExpr], dict[str, CountExpr]]:
        """(requirements, consumption) as the model proposes them, before the rules."""
        if not isinstance(answer, FailureAnswer):
            req = answer.updated_requirements
            cons = answer.updated_consumption
            return (
                dict(spec.requirements if req is None else req),
                dict(spec.consumption if cons is None else cons),
            )
        req = dict(spec.requirements)  # failure analysis only adds or raises
        for key, expr in (answer.updated_requirements or {}).items():
            if key in req and expr.ceil(n) < req[key].ceil(n):
                notes.append(f"kept {key!r} >= {req[key]}: failure analysis only adds or raises")
            else:
                req[key] = expr
        for key in answer.suggested_prerequisites:
            req.setdefault(key, CountExpr.constant(1))
        return req, {**spec.consumption, **(answer.updated_consumption or {})}

    def _proposed_gain(
        self, spec: SkillSpec, answer: SuccessAnswer, notes: list[str]
    ) -> dict[str, GainSpec]:
        """The skill's gain with the model's new amounts for keys it already gains."""
        gain = dict(spec.gain)
        for key, expr in (answer.updated_gain or {}).items():
            if key not in spec.gain:
                notes.append(f"refused gain {key!r}: only amounts of existing gains may change")
            else:
                gain[key] = spec.gain[key].model_copy(update={"expression": expr})
        candidate = spec.model_copy(update={"gain": gain})
        errors = [p for p in skill_problems(candidate, self.registry) if p.severity == "error"]
        if errors and gain != spec.gain:
            notes.append(f"refused the gain change: {errors[0].message}")
            return dict(spec.gain)
        return gain

    def _revise(
        self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence, answer: SuccessAnswer
    ) -> tuple[SkillSpec, list[str]]:
        """The answer applied to ``spec`` through apply_rules; ValueError if it cannot be."""
        notes: list[str] = []
        req, cons = self._proposed_counts(spec, answer, evidence.n, notes)
        gained = spec.model_copy(update={"gain": self._proposed_gain(spec, answer, notes)})
        if isinstance(answer, FailureAnswer) and answer.learn_survival:
            fails = [e for e in evidence.executions if not e.success]
            block = SymbolicAnalyst(self.registry).target_block(spec)
            # the need the recorded deaths point to; all three when none dominates
            need = death_need(fails, block)
            gained = shaped_for_survival(gained, need)
            if need is not None and self.survival_needs == "exhausted":
                for other in also_exhausted(gained, need, exhausted(fails), len(fails)):
                    gained = shaped_for_survival(gained, other)
        gained = SkillSpec.model_validate(gained.model_dump(mode="json"))
        revised, rule_notes = apply_rules(gained, req, cons, evidence, kb, self.registry)
        errors = [p for p in skill_problems(revised, self.registry) if p.severity == "error"]
        if errors:
            raise ValueError(f"the revised skill is invalid: {errors[0]}")
        return revised, notes + rule_notes

    def review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        """A revision of ``spec`` from ``evidence``, or None to keep it (or on LLM failure)."""
        self.last_error, self.last_details = None, {}
        template_id = f"analysis_{evidence.kind}"
        try:
            template_id, answer = self._ask(spec, kb, evidence)
            revised, notes = self._revise(spec, kb, evidence, answer)
        except (LLMError, ValueError) as error:
            self.last_error = f"{template_id}: {type(error).__name__}: {error}"
            return None
        reasons = (
            _changes(spec.requirements, revised.requirements, "requirements")
            + _changes(spec.consumption, revised.consumption, "consumption")
            + _changes(_gain_counts(spec), _gain_counts(revised), "gain")
        )
        before, after = survival_text(reward_of(spec)), survival_text(reward_of(revised))
        if after != before:
            reasons.append(f"reward.survival {before} -> {after}")
        discounts = reward_of(spec).discount, reward_of(revised).discount
        if discounts[0] != discounts[1]:
            reasons.append(f"reward.discount {discount_text(discounts[0])} -> {discounts[1]:g}")
        details: dict[str, Any] = {
            "template": template_id,
            "answer": answer.model_dump(mode="json"),
            "notes": notes,
        }
        if isinstance(answer, FailureAnswer) and answer.failure_analysis:
            details["failure_analysis"] = answer.failure_analysis
            reasons.insert(0, f"failure analysis: {answer.failure_analysis}")
        self.last_details = details
        if revised == spec:
            return None
        return Revision(spec=revised, analyst=self.name, reasons=tuple(reasons), details=details)
