"""Trajectory analysis inside the curriculum (§3.4, Appendix D.2).

When the skill in training first succeeds, the policy is recorded on its chain until
K successful executions of the target are seen (a few recording rounds at most), and
the analyst reviews them. A revised target spec restarts the skill (one that changes
its reward alone keeps training the same expert: ``reward_only_change``); revised specs of
already trained prerequisites (seen in the same recordings) update the KB and the
plan without retraining them: the online adaptation of §4.5. A skill that ends its
budget below the failure threshold has its failed executions reviewed for missing
prerequisites. Every version is kept in RUN_DIR/specs with its diff and evidence.

Revisions are held steady (issue 13, item 0): decreases are attributed to the skill
whose work they are (:mod:`scalar.analysis.attribution`), and counts that would
oscillate are held back (:mod:`scalar.algos.scalar.steadiness`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from scalar.algos.scalar.record import make_recorder
from scalar.algos.scalar.steadiness import CountHistory
from scalar.analysis.attribution import Attribution, absorbed_part
from scalar.analysis.recordings import concat, extract
from scalar.analysis.revision import Analyst, Evidence, Revision, spec_diff
from scalar.analysis.symbolic_analyst import SURVIVAL_REVIEWS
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
    """Recording rounds at most when the chain's episode length is not known yet."""
    window_episodes: float = 2.0
    """Otherwise a recording spans this many of the chain's mean training episode
    length (Eat Plant's ~600-step wait needs more than 4 x 256 steps)..."""
    max_record_steps: int = 4096
    """...but never more env steps than this (a recording stops at K successes)."""
    failure_below: float = 0.02
    """A skill whose budget ends below this success rate gets failure analysis."""
    adapt_trained: bool = True
    """Also review trained prerequisites seen in the recordings (online adaptation)."""
    min_prerequisite_successes: int = 3
    """Successful executions a trained prerequisite needs before it is reviewed."""
    confirm_undo: bool = True
    """A revision that sets a count back to an earlier value is kept only if a second,
    independent recording gives the same value."""
    max_count_changes: int = 2
    """Changes one skill's count of one item may have in a run; later ones are refused
    (an oscillating count stops restarting its skill)."""
    survival_needs: str = "first"
    """What a review of deaths from a need shapes (``--survival-review``): ``first``, the
    need that ran out first; ``exhausted``, with it every need not yet paid for that was
    at 0 at the end of a quarter of the failures (the symbolic analyst's
    SURVIVAL_REVIEWS)."""

    def __post_init__(self):
        if self.survival_needs not in SURVIVAL_REVIEWS:
            raise ValueError(
                f"analysis.survival_needs must be one of {', '.join(SURVIVAL_REVIEWS)}, "
                f"got {self.survival_needs!r}"
            )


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
        self,
        learner,
        analyst: Analyst,
        registry,
        cfg: AnalysisConfig,
        run: RunDir,
        goal: str,
        merge_ephemeral: bool = False,
    ):
        self.learner, self.analyst, self.registry = learner, analyst, registry
        self.cfg, self.run, self.goal = cfg, run, goal
        self.merge_ephemeral = merge_ephemeral
        """Plans fold ephemeral skills into their users (ephemeral substitution)."""
        self._record = None
        self.reviewed: set[tuple[str, str]] = set()
        """(skill, spec json) already reviewed as a trained prerequisite."""
        self.history = CountHistory(
            run.path / "specs", cfg.max_count_changes, confirm_undo=cfg.confirm_undo
        )
        """The counts each skill has held, to hold revisions steady."""
        self.episode_length: float | None = None
        """The chain's mean episode length in training (set by the curriculum)."""
        self.target_bound: Callable[[SkillSpec, SkillSpec], str | None] | None = None
        """Why a revision (old, new) of the skill in training may not be made now (its
        restarts or reshapes spent), None if it may; set by the curriculum. A refused
        revision is logged and the skill trains on: it never ends a skill's training."""

    @property
    def rounds(self) -> int:
        """Recording rounds at most: enough for ``window_episodes`` mean episodes of the
        chain, within ``max_record_steps``; ``max_rounds`` while the length is unknown."""
        cfg = self.cfg
        if not self.episode_length:
            return cfg.max_rounds
        window = min(cfg.window_episodes * self.episode_length, cfg.max_record_steps)
        return max(1, math.ceil(window / cfg.record_steps))

    @property
    def unfinished_after(self) -> int:
        """Steps an execution must have run, still going when the recording ends, to be
        kept as an ``unfinished`` failure: half a round, or the chain's mean episode
        length when that is longer (within half the window). An agent alive at the
        chain's typical length has not failed yet: Eat Plant's, waiting 600 steps for
        its plant in ~250-step episodes, were counted at 128 steps, and such "timeouts"
        outnumbered the deaths that said what they lacked in four reviews of five."""
        floor = self.cfg.record_steps // 2
        if not self.episode_length:
            return floor
        window = self.rounds * self.cfg.record_steps
        return max(floor, min(math.ceil(self.episode_length), window // 2))

    def record(self, state, steps, success: bool, salt: int = 0) -> dict[int, list[Execution]]:
        """Executions per plan step. For successes, recorded until the target has K (the
        paper's first K); for failures, the whole window, each env's first execution
        of a step (``extract(first_per_env=True)``): a sample of how the executions end,
        where the first K failures to end would be the quickest deaths.

        ``salt`` picks other worlds and actions (a second, independent recording)."""
        if self._record is None:
            self._record = make_recorder(self.learner, self.cfg.record_steps)
        target = len(steps) - 1
        pairs = [(s.skill, s.n) for s in steps]
        carry, traces, found = (state.chain, state.memory), [], {}
        for round_ in range(self.rounds):
            key = jax.random.fold_in(state.key, 7919 + 1009 * salt + round_)
            carry, trace = self._record(state, carry, key, jnp.bool_(round_ == 0))
            traces.append(jax.device_get(trace))
            if not success:
                continue
            found = extract(concat(traces), self.registry, pairs, limit=self.cfg.k)
            if sum(e.success for e in found[target]) >= self.cfg.k:
                break
        if not success:
            found = extract(
                concat(traces),
                self.registry,
                pairs,
                unfinished_after=self.unfinished_after,
                first_per_env=True,
            )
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
            again = self._again(state, steps, len(steps) - 1, evidence)
            outcome.target = self._review(kb.skill(target.skill), kb, evidence, again, bounded=True)
        if outcome.target is None and self.cfg.adapt_trained:
            revisions = []
            for i in range(len(steps)):  # the skills steps folded in, the target's too
                kb = self._review_absorbed(state, kb, steps, i, found, plan, revisions, context)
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
                revision = self._review(spec, kb, evidence, self._again(state, steps, i, evidence))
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
            kb = self._review_absorbed(state, kb, steps, i, found, plan, revisions, {})
            good = tuple(e for e in found[i] if e.success)
            if len(good) < self.cfg.min_prerequisite_successes:
                continue
            evidence = Evidence("success", step.skill, step.n, good, plan=plan, trained=True)
            again = self._again(state, steps, i, evidence)
            revision = self._review(kb.skill(step.skill), kb, evidence, again)
            if revision is not None:
                revisions.append(revision)
                kb = replace_skill(kb, revision.spec)
        return revisions

    def _review_absorbed(self, state, kb, steps, i, found, plan, revisions, context):
        """Review the skills step ``i`` folded in (ephemeral substitution) from its
        successes, each cut at that skill's own work (a placed table); revisions are
        appended to ``revisions``; returns the KB with them. The skill is not retrained:
        its user carries it out."""
        step = steps[i]
        for name, n in getattr(step, "absorbed", ()):
            spec = kb.skill(name)
            mark = (name, spec.model_dump_json())
            if mark in self.reviewed:
                continue
            attribution = Attribution(kb, kb.skill(step.skill))
            parts = [absorbed_part(e, attribution, name, n) for e in found[i] if e.success]
            good = tuple(p for p in parts if p is not None)
            if len(good) < self.cfg.min_prerequisite_successes:
                continue
            self.reviewed.add(mark)
            evidence = Evidence("success", name, n, good, plan=plan, trained=True, **context)
            revision = self._review(spec, kb, evidence)
            if revision is not None:
                revisions.append(revision)
                kb = replace_skill(kb, revision.spec)
        return kb

    def on_failure(self, state, kb: KnowledgeBase, steps, context: dict) -> ReviewOutcome:
        """Review the target's failed executions for missing prerequisites."""
        found = self.record(state, steps, success=False)
        target = steps[-1]
        fails = tuple(e for e in found[len(steps) - 1] if not e.success)
        outcome = ReviewOutcome(kb)
        plan = tuple((s.skill, s.n) for s in steps)
        # reviewed even with no failed execution seen: then the target was never reached
        evidence = Evidence("failure", target.skill, target.n, fails, plan=plan, **context)
        outcome.target = self._review(kb.skill(target.skill), kb, evidence, bounded=True)
        return outcome

    def _again(self, state, steps, index: int, evidence: Evidence):
        """A second recording's successes of plan step ``index``, as evidence like
        ``evidence`` (called only to confirm an undo)."""

        def record_again() -> Evidence:
            found = self.record(state, steps, success=True, salt=1)
            wins = tuple(e for e in found[index] if e.success)
            return Evidence(
                "success",
                evidence.skill,
                evidence.n,
                wins,
                success_rate=evidence.success_rate,
                frames=evidence.frames,
                plan=evidence.plan,
                trained=evidence.trained,
            )

        return record_again

    def _review(
        self,
        spec: SkillSpec,
        kb: KnowledgeBase,
        evidence: Evidence,
        again=None,
        bounded: bool = False,
    ):
        """The analyst's revision of ``spec``, held steady and checked, or None; a
        ``bounded`` review (the skill in training) also answers to ``target_bound``."""
        revision = self.analyst.review(spec, kb, evidence)
        if revision is None or revision.spec == spec:
            # an unchanged spec may still come with the analyst's reasons (a survival need
            # already paid for, a failure cause nothing in the KB answers)
            self._log(spec, None, evidence, reasons=revision.reasons if revision else ())
            return None
        proposed = revision
        revision, held = self.history.steady(spec, kb, revision, self.analyst, again)
        if revision is None:
            self._refused(spec, proposed, evidence, "; ".join(held))
            return None
        problem = self._unplannable(replace_skill(kb, revision.spec))
        if not problem and bounded and self.target_bound is not None:
            problem = self.target_bound(spec, revision.spec)
        if problem:
            self._refused(spec, revision, evidence, problem)
            return None
        if held:
            revision = Revision(
                revision.spec,
                revision.analyst,
                (*revision.reasons, *held),
                revision.details,
            )
        self._save_version(spec, revision, evidence, kb)
        return revision

    def held_values(self, skill: str, key: str, current: SkillSpec) -> list[tuple]:
        """The counts of ``key`` that ``skill`` has held in this run (:class:`CountHistory`)."""
        return self.history.held_values(skill, key, current)

    def _unplannable(self, kb: KnowledgeBase) -> str | None:
        """Why a run cannot go on with ``kb``, or None: the goal no longer plans (e.g. a
        cycle), or its plan outgrows the shapes the run compiled (plan length, the
        routing bound, K_max). Such a revision is refused and the run goes on."""
        try:
            steps = make_plan(kb, self.goal, merge_ephemeral=self.merge_ephemeral).steps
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
                f"bound {bound} (--max-active)"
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
        reasons: tuple[str, ...] = (),
        proposed: dict | None = None,
    ) -> None:
        line = {
            "skill": spec.skill_name,
            "kind": evidence.kind,
            "trained": evidence.trained,
            "executions": len(evidence.executions),
            "analyst": self.analyst.name,
            "changed": revision is not None,
            "reasons": list(revision.reasons) if revision else list(reasons),
        }
        if refused:
            line["refused"] = refused
        if proposed:
            line["proposed"] = proposed
        with (self.run.path / "analysis.jsonl").open("a") as f:
            f.write(json.dumps(line) + "\n")

    def _refused(self, spec: SkillSpec, proposed: Revision, evidence: Evidence, why: str):
        """Log a revision that is not made: what the analyst found and proposed (its
        reasons and the diff), and why it was refused."""
        self._log(
            spec,
            None,
            evidence,
            refused=why,
            reasons=proposed.reasons,
            proposed=spec_diff(spec, proposed.spec),
        )

    def _save_version(
        self, old: SkillSpec, revision: Revision, evidence: Evidence, kb: KnowledgeBase
    ) -> None:
        """RUN_DIR/specs/<skill>.vN.json: before, after, diff, reasons and evidence."""
        self._log(old, revision, evidence)
        self.history.saved(old)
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
            "evidence_text": render_many(
                list(evidence.executions), owner=Attribution(kb, old).owner
            ),
        }
        path = folder / f"{slug}.v{version}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        tmp.replace(path)


def replace_skill(kb: KnowledgeBase, spec: SkillSpec) -> KnowledgeBase:
    skills = tuple(spec if s.skill_name == spec.skill_name else s for s in kb.skills)
    return kb.model_copy(update={"skills": skills})
