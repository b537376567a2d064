"""Trajectory analysis inside the curriculum (§3.4, Appendix D.2).

When the skill in training first succeeds, the policy is recorded on its chain until
K successful executions of the target are seen (a few recording rounds at most), and
the analyst reviews them. A revised target spec restarts the skill; revised specs of
already trained prerequisites (seen in the same recordings) update the KB and the
plan without retraining them: the online adaptation of §4.5. A skill that ends its
budget below the failure threshold has its failed executions reviewed for missing
prerequisites. Every version is kept in RUN_DIR/specs with its diff and evidence.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import jax

from scalar.algos.scalar.record import make_recorder
from scalar.analysis.recordings import concat, extract
from scalar.analysis.revision import Analyst, Evidence, Revision, spec_diff
from scalar.analysis.trajectory import Execution, render_many
from scalar.experiments.rundir import RunDir
from scalar.planner import PlanningError
from scalar.planner import plan as make_plan
from scalar.skills.schema import KnowledgeBase, SkillSpec


@dataclass(frozen=True)
class AnalysisConfig:
    """How trajectory analysis runs (stored in config.json)."""

    enabled: bool = True
    """False: the paper's w/o-trajectory-analysis ablation."""
    k: int = 10
    """Successful executions analysed per skill (the paper's K)."""
    record_steps: int = 256
    """Env steps per recording round."""
    max_rounds: int = 4
    """Recording rounds at most per analysis (fewer executions are analysed if rare)."""
    failure_below: float = 0.02
    """A skill whose budget ends below this success rate gets failure analysis."""
    adapt_trained: bool = True
    """Also review trained prerequisites seen in the recordings (online adaptation)."""
    min_prerequisite_successes: int = 3
    """Successful executions a trained prerequisite needs before it is reviewed."""


@dataclass
class ReviewOutcome:
    """What an analysis changed: the target (restart), prerequisites (replan), or nothing."""

    kb: KnowledgeBase
    """The KB with the prerequisites' revisions; the caller applies the target's."""
    target: Revision | None = None
    prerequisites: tuple[Revision, ...] = ()

    @property
    def changed(self) -> bool:
        return self.target is not None or bool(self.prerequisites)


class TrajectoryAnalysis:
    """Records executions with the learner's policy and hands them to an analyst."""

    def __init__(
        self, learner, analyst: Analyst, registry, cfg: AnalysisConfig, run: RunDir, goal: str
    ):
        self.learner, self.analyst, self.registry = learner, analyst, registry
        self.cfg, self.run, self.goal = cfg, run, goal
        self._record = None
        self.reviewed: set[tuple[str, str]] = set()
        """(skill, spec json) already reviewed as a trained prerequisite."""

    def record(self, state, steps, success: bool) -> dict[int, list[Execution]]:
        """Executions per plan step, recorded until the target has K of the wanted kind."""
        if self._record is None:
            self._record = make_recorder(self.learner, self.cfg.record_steps)
        target = len(steps) - 1
        pairs = [(s.skill, s.n) for s in steps]
        carry, traces, found = (state.chain, state.memory), [], {}
        for round_ in range(self.cfg.max_rounds):
            key = jax.random.fold_in(state.key, 7919 + round_)
            carry, trace = self._record(state, carry, key, round_ == 0)
            traces.append(jax.device_get(trace))
            unfinished = None if success else self.cfg.record_steps // 2
            found = extract(
                concat(traces), self.registry, pairs, limit=self.cfg.k, unfinished_after=unfinished
            )
            if sum(e.success == success for e in found[target]) >= self.cfg.k:
                break
        return found

    def on_success(self, state, kb: KnowledgeBase, steps, trained: set[str], context: dict):
        """Review the target's first successes (and trained prerequisites); a ReviewOutcome."""
        found = self.record(state, steps, success=True)
        plan = tuple((s.skill, s.n) for s in steps)
        target = steps[-1]
        outcome = ReviewOutcome(kb)
        wins = tuple(e for e in found[len(steps) - 1] if e.success)
        if wins:
            evidence = Evidence("success", target.skill, target.n, wins, plan=plan, **context)
            outcome.target = self._review(kb.skill(target.skill), kb, evidence)
        if outcome.target is None and self.cfg.adapt_trained:
            revisions = []
            for i, step in enumerate(steps[:-1]):
                spec = kb.skill(step.skill)
                mark = (step.skill, spec.model_dump_json())
                good = tuple(e for e in found[i] if e.success)
                if step.skill not in trained or mark in self.reviewed:
                    continue
                if len(good) < self.cfg.min_prerequisite_successes:
                    continue
                self.reviewed.add(mark)
                evidence = Evidence(
                    "success", step.skill, step.n, good, plan=plan, trained=True, **context
                )
                revision = self._review(spec, kb, evidence)
                if revision is not None:
                    revisions.append(revision)
                    kb = replace_skill(kb, revision.spec)
            outcome.prerequisites = tuple(revisions)
        outcome.kb = kb
        return outcome

    def review_trained(self, state, kb: KnowledgeBase, steps) -> list[Revision]:
        """After training: review every step's skill from one recording of the plan."""
        found = self.record(state, steps, success=True)
        plan = tuple((s.skill, s.n) for s in steps)
        revisions = []
        for i, step in enumerate(steps):
            good = tuple(e for e in found[i] if e.success)
            if len(good) < self.cfg.min_prerequisite_successes:
                continue
            evidence = Evidence("success", step.skill, step.n, good, plan=plan, trained=True)
            revision = self._review(kb.skill(step.skill), kb, evidence)
            if revision is not None:
                revisions.append(revision)
                kb = replace_skill(kb, revision.spec)
        return revisions

    def on_failure(self, state, kb: KnowledgeBase, steps, context: dict) -> ReviewOutcome:
        """Review the target's failed executions for missing prerequisites."""
        found = self.record(state, steps, success=False)
        target = steps[-1]
        fails = tuple(e for e in found[len(steps) - 1] if not e.success)
        outcome = ReviewOutcome(kb)
        plan = tuple((s.skill, s.n) for s in steps)
        # reviewed even with no failed execution seen: then the target was never reached
        evidence = Evidence("failure", target.skill, target.n, fails, plan=plan, **context)
        outcome.target = self._review(kb.skill(target.skill), kb, evidence)
        return outcome

    def _review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence):
        revision = self.analyst.review(spec, kb, evidence)
        if revision is None or revision.spec == spec:
            self._log(spec, None, evidence)
            return None
        problem = self._unplannable(replace_skill(kb, revision.spec))
        if problem:
            self._log(spec, None, evidence, refused=problem)
            return None
        self._save_version(spec, revision, evidence)
        return revision

    def _unplannable(self, kb: KnowledgeBase) -> str | None:
        """Why a run cannot go on with ``kb``, or None: the goal no longer plans (e.g. a
        cycle), or its plan outgrows the shapes the run compiled (plan length, the
        routing bound, K_max). Such a revision is refused and the run goes on."""
        try:
            steps = make_plan(kb, self.goal).steps
        except (PlanningError, ValueError) as err:
            return f"goal {self.goal!r} unplannable: {str(err).splitlines()[0]}"
        scalar = self.learner.scalar
        bound = self.learner.network_config.max_active
        distinct = len({s.skill for s in steps})
        if len(steps) > scalar.max_plan:
            return f"the plan would have {len(steps)} steps, more than max_plan {scalar.max_plan}"
        if distinct > bound:
            return (
                f"the plan would route {distinct} distinct skills, more than the run's routing "
                f"bound {bound} (ScalarConfig.max_active)"
            )
        if len(kb.skills) > scalar.max_skills:
            return f"the KB would hold {len(kb.skills)} skills, more than K_max {scalar.max_skills}"
        return None

    def _log(
        self,
        spec: SkillSpec,
        revision: Revision | None,
        evidence: Evidence,
        refused: str | None = None,
    ) -> None:
        line = {
            "skill": spec.skill_name,
            "kind": evidence.kind,
            "trained": evidence.trained,
            "executions": len(evidence.executions),
            "analyst": self.analyst.name,
            "changed": revision is not None,
            "reasons": list(revision.reasons) if revision else [],
        }
        if refused:
            line["refused"] = refused
        with (self.run.path / "analysis.jsonl").open("a") as f:
            f.write(json.dumps(line) + "\n")

    def _save_version(self, old: SkillSpec, revision: Revision, evidence: Evidence) -> None:
        """RUN_DIR/specs/<skill>.vN.json: before, after, diff, reasons and evidence."""
        self._log(old, revision, evidence)
        folder = self.run.path / "specs"
        folder.mkdir(exist_ok=True)
        slug = old.skill_name.lower().replace(" ", "_")
        version = 1 + len(list(folder.glob(f"{slug}.v*.json")))
        record = {
            "skill": old.skill_name,
            "version": version,
            "analyst": revision.analyst,
            "reasons": list(revision.reasons),
            "diff": spec_diff(old, revision.spec),
            "before": old.model_dump(mode="json"),
            "after": revision.spec.model_dump(mode="json"),
            "details": revision.details,
            "evidence": evidence.to_dict(),
            "evidence_text": render_many(list(evidence.executions)),
        }
        path = folder / f"{slug}.v{version}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        tmp.replace(path)


def replace_skill(kb: KnowledgeBase, spec: SkillSpec) -> KnowledgeBase:
    skills = tuple(spec if s.skill_name == spec.skill_name else s for s in kb.skills)
    return kb.model_copy(update={"skills": skills})
