"""The trajectory-analysis seam (§3.4) and the rules every revision obeys (Appendix E.5).

An analyst reads :class:`Evidence` (recorded executions of one skill) and proposes a
revised spec. Whoever proposes it (the symbolic analyst, an LLM), :func:`apply_rules`
decides what is kept, so a model cannot break the invariants:

- requirements are a superset of consumption;
- a durable requirement (a tool, an achievement) is never dropped or lowered unless a
  successful execution proves it: the skill succeeded while the factor stayed below
  the stated amount the whole time;
- every requirement key is a gain of some skill in the KB (failure analysis may only
  add prerequisites the library can provide).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Literal, Protocol

from scalar.analysis.trajectory import Execution
from scalar.skills.expressions import CountExpr
from scalar.skills.schema import KnowledgeBase, SkillSpec, reward_of, survival_text
from scalar.symbolic.registry import FactorRegistry

EvidenceKind = Literal["success", "failure"]


@dataclass(frozen=True)
class Evidence:
    """Recorded executions of one skill, and the training context they came from."""

    kind: EvidenceKind
    skill: str
    n: int
    """The count the plan runs the skill with (the instance the executions show)."""
    executions: tuple[Execution, ...]
    success_rate: float = 0.0
    frames: int = 0
    plan: tuple[tuple[str, int], ...] = ()
    trained: bool = False
    """The skill had already graduated (online adaptation, §4.5)."""

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "skill": self.skill,
            "n": self.n,
            "success_rate": self.success_rate,
            "frames": self.frames,
            "plan": [list(p) for p in self.plan],
            "trained": self.trained,
            "executions": [e.to_dict() for e in self.executions],
        }


@dataclass(frozen=True)
class Revision:
    """A revised spec with the reasons, as an analyst reports it."""

    spec: SkillSpec
    analyst: str
    reasons: tuple[str, ...] = ()
    details: dict = field(default_factory=dict)
    """Analyst-specific extras (e.g. the failure cause, the LLM's raw answer)."""


class Analyst(Protocol):
    """Returns a revision, or None to keep the skill as it is."""

    name: str

    def review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None: ...


class NoOpAnalyst:
    """Keeps every spec unchanged (``--analysis off``: the paper's w/o-analysis ablation)."""

    name = "none"

    def review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        return None


def is_durable(registry: FactorRegistry, key: str) -> bool:
    """Tools, achievements, levels: requirements that a skill uses but never uses up."""
    if key not in registry:
        return False
    factor = registry[key]
    return factor.kind != "inventory" or factor.binary


def proven_unneeded(key: str, amount: float, executions: tuple[Execution, ...]) -> float | None:
    """The highest level ``key`` reached in a success that stayed below ``amount``, if any.

    A requirement is disproved only by a success that never had it.
    """
    below = [e.peak(key) for e in executions if e.success and e.peak(key) < amount]
    return max(below) if below else None


def provided_gains(kb: KnowledgeBase) -> set[str]:
    return {key for skill in kb.skills for key in skill.gain}


def expression_like(old: CountExpr | None, value: float, n: int) -> CountExpr:
    """``value`` observed at count ``n``, written in the shape of ``old`` (per-n or fixed)."""
    amount = Fraction(value).limit_denominator(100)
    if old is not None and old.a > 0 and old.b == 0 and n > 0:
        return CountExpr(amount / n, Fraction(0))
    return CountExpr(Fraction(0), amount)


def spec_diff(old: SkillSpec, new: SkillSpec) -> dict[str, dict[str, list]]:
    """Per field, key -> [before, after] for every count that changed (and the reward's
    survival weight and discount, the reward terms analysis revises)."""
    out: dict[str, dict[str, list]] = {}
    for name in ("requirements", "consumption"):
        a, b = getattr(old, name), getattr(new, name)
        changed = {
            k: [str(a[k]) if k in a else None, str(b[k]) if k in b else None]
            for k in sorted(set(a) | set(b))
            if str(a.get(k)) != str(b.get(k))
        }
        if changed:
            out[name] = changed
    ga = {k: str(g.expression) for k, g in old.gain.items()}
    gb = {k: str(g.expression) for k, g in new.gain.items()}
    if ga != gb:
        out["gain"] = {
            k: [ga.get(k), gb.get(k)] for k in sorted(set(ga) | set(gb)) if ga.get(k) != gb.get(k)
        }
    survival = [survival_text(reward_of(s)) for s in (old, new)]
    if survival[0] != survival[1]:
        out["reward"] = {"survival": survival}
    discount = [reward_of(s).discount for s in (old, new)]
    if discount[0] != discount[1]:
        out.setdefault("reward", {})["discount"] = discount
    return out


def apply_rules(
    old: SkillSpec,
    requirements: Mapping[str, CountExpr],
    consumption: Mapping[str, CountExpr],
    evidence: Evidence,
    kb: KnowledgeBase,
    registry: FactorRegistry,
) -> tuple[SkillSpec, list[str]]:
    """``old`` with the proposed counts, after the invariants; returns (spec, notes).

    Notes say what was refused and why (kept in the spec history).
    """
    notes: list[str] = []
    n = evidence.n
    gains = provided_gains(kb)
    req: dict[str, CountExpr] = {}
    for key, expr in requirements.items():
        if key not in registry:
            notes.append(f"refused requirement {key!r}: not a factor of this env")
        elif key not in gains and key not in old.requirements:
            notes.append(f"refused requirement {key!r}: no skill in the KB gains it")
        else:
            req[key] = expr
    for key, expr in old.requirements.items():
        if not is_durable(registry, key):
            continue
        new = req.get(key)
        if new is not None and new.ceil(n) >= expr.ceil(n):
            continue
        proof = proven_unneeded(key, expr.ceil(n), evidence.executions)
        if proof is None:
            req[key] = expr
            notes.append(f"kept {key!r} >= {expr}: no success proves it unneeded")
        elif proof > 0:
            req[key] = CountExpr(Fraction(0), Fraction(proof).limit_denominator(100))
        else:
            req.pop(key, None)
    cons = {key: expr for key, expr in consumption.items() if expr.ceil(n) > 0}
    for key, expr in cons.items():
        if is_durable(registry, key):
            notes.append(f"{key!r} is durable; it is required, not consumed")
        have = req.get(key)
        if have is None or have.ceil(n) < expr.ceil(n) or have.a < expr.a:
            req[key] = expr
    cons = {k: v for k, v in cons.items() if not is_durable(registry, k)}
    spec = old.model_copy(update={"requirements": req, "consumption": cons})
    return SkillSpec.model_validate(spec.model_dump(mode="json")), notes


class CrossChecked:
    """The primary analyst's revision, with a second analyst's view kept beside it.

    Used to run the symbolic analyst next to an LLM: the LLM decides; the symbolic
    result and whether the two agree are recorded in the revision's details.
    """

    def __init__(self, primary: Analyst, check: Analyst):
        self.primary, self.check = primary, check
        self.name = f"{primary.name}+{check.name}"

    def review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        revision = self.primary.review(spec, kb, evidence)
        second = self.check.review(spec, kb, evidence)
        if revision is None:
            return None
        check = None if second is None else second.spec.model_dump(mode="json")
        agree = second is not None and second.spec == revision.spec
        details = {
            **revision.details,
            "cross_check": {"analyst": self.check.name, "spec": check, "agrees": agree},
        }
        return Revision(revision.spec, revision.analyst, revision.reasons, details)
