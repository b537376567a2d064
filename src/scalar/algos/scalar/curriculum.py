"""The SCALAR curriculum (Algorithms 1 and 2): plan, train the first untrained skill with
its prerequisites, graduate, save the library, repeat until the goal skill is trained.

Host code: it calls the planner and the jitted ScalarLearner, never the reverse.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos.scalar.chain import PlanArrays
from scalar.algos.scalar.evaluate import ScalarEvaluator
from scalar.algos.scalar.extend import continued, extension
from scalar.algos.scalar.learner import ScalarConfig, ScalarLearner
from scalar.algos.scalar.library import Library, SkillRecord, load_library, save_library
from scalar.algos.scalar.network import BackboneConfig
from scalar.algos.scalar.progress import (
    SkillCheckpoint,
    clear_progress,
    read_progress,
    restore_state,
    write_progress,
)
from scalar.algos.scalar.review import TrajectoryAnalysis, replace_skill
from scalar.algos.scalar.run_analyst import build_analyst
from scalar.algos.scalar.run_config import TrainRunConfig, load_run_kb
from scalar.algos.scalar.tasks import SkillProgress, next_task, routing_bound
from scalar.algos.scalar.trxl import ScalarTRXLLearner
from scalar.analysis.revision import Analyst
from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import RESERVE_COUNTERS
from scalar.experiments.curves import Curves
from scalar.experiments.rundir import RunDir
from scalar.experiments.sinks import Sink
from scalar.planner import plan as make_plan
from scalar.rl.checkpoint import CheckpointError
from scalar.rl.config import PPOConfig
from scalar.rl.devices import device_count
from scalar.rl.skeleton import check_finite
from scalar.skills import parse_kb
from scalar.skills.compile import compile_skills, skill_index
from scalar.skills.schema import SkillSpec, reward_only_change


def make_learner(env, ppo: PPOConfig, scalar: ScalarConfig, frames_per_skill: int, reset_prob):
    """SCALAR-FC's or SCALAR-TRXL's learner, as ``scalar.backbone`` says. SCALAR-TRXL
    saves memories with frontiers whenever restores can happen (``reset_prob`` > 0),
    unless ``scalar.memory_restores`` is off."""
    if scalar.backbone == "trxl":
        restores = scalar.memory_restores and reset_prob > 0
        return ScalarTRXLLearner(env, ppo, scalar, frames_per_skill, memory_restores=restores)
    return ScalarLearner(env, ppo, scalar, frames_per_skill)


def backbone_of(learner) -> BackboneConfig | None:
    """What the library records about the network before the experts (None: FC)."""
    return getattr(learner.net, "backbone", None)


@dataclass
class _SkillRun:
    """Bookkeeping of the skill in training, across replans of its prerequisites."""

    spent_updates: int = 0
    analyzed: bool = False
    budget: int | None = None
    """Updates this skill may spend, fixed when it first starts (see ``_budget``)."""


def _budget(cfg: TrainRunConfig, derived, used_frames: int, is_goal: bool) -> int:
    """A skill's budget in updates: ``frames_per_skill``, or with ``total_frames`` the
    least of that and what remains, the goal taking all that remains."""
    per_skill = derived.num_updates
    if cfg.total_frames is None:
        return per_skill
    left = max(0, cfg.total_frames - used_frames) // derived.frames_per_update
    return left if is_goal else min(per_skill, left)


def train_scalar(
    cfg: TrainRunConfig,
    run: RunDir,
    sinks: Sequence[Sink] = (),
    progress: Callable[[dict], None] | None = None,
    analyst: Analyst | None = None,
) -> Library:
    """Run (or resume) the curriculum in ``run``; returns the final library."""
    env = CraftaxEnv(cfg.env)
    registry = env.registry
    merge = cfg.ephemeral_substitution
    analyst = analyst or build_analyst(
        cfg.llm, cfg.analysis.enabled, registry, run.path, cfg.analysis.survival_needs
    )
    lib_path = run.path / "library"
    library = load_library(lib_path) if lib_path.exists() else None
    kb = parse_kb(library.kb) if library else load_run_kb(cfg)
    learner = make_learner(
        env,
        cfg.ppo,
        routing_bound(cfg.scalar, kb, cfg.goal, merge),
        cfg.frames_per_skill,
        cfg.reset_prob,
    )
    if library is None:
        library = Library(
            learner.network_config, kb.model_dump(mode="json"), backbone=backbone_of(learner)
        )
    elif library.backbone != backbone_of(learner):
        raise ValueError(f"{lib_path}: its network is not the one this run's config describes")
    analysis = TrajectoryAnalysis(
        learner, analyst, registry, cfg.analysis, run, cfg.goal, merge_ephemeral=merge
    )
    analysis.target_bound = lambda old, new: _bound_reached(old, new, library, cfg)
    table = compile_skills(
        kb.skills, registry, max_skills=cfg.scalar.max_skills, health_regain=cfg.health_regain
    )
    ids = skill_index(kb.skills)
    key = jax.random.PRNGKey(cfg.seed + len(library.records))
    first = PlanArrays.build([(0, 1)], cfg.scalar.max_plan)
    state = learner.init(key, table, first, cfg.reset_prob)
    if library.params is not None:
        state = state.replace(params=library.params, opt_state=learner.tx.init(library.params))
    if device_count(None) > 1:  # the envs split over every accelerator (scalar.rl.devices)
        state = learner.place(state)
    # frames spent: the library's skills, and on a resume also what the run spent on
    # attempts it then discarded (refined skills, the skill a crash interrupted), as its
    # last metrics record counts them; budgets and curves go on from there
    spent = [r.get("frames", 0) for r in run.read_metrics()[-1:]]
    total_frames = max([sum(r.frames for r in library.records), *spent])
    restarts = library.restarts  # saved with the library: the bound holds across resumes
    retrains: dict[str, int] = {}
    runs: dict[str, _SkillRun] = {}
    # a mid-skill checkpoint of this library: the skill in training goes on from it
    pending = read_progress(run.path, len(library.records), library.kb)
    run_frames = total_frames
    if pending is not None:
        total_frames, run_frames = pending.attempt_start_frames, pending.run_frames
        run.truncate_metrics(frames=run_frames)  # logged after it: they are trained again
        runs = {k: _SkillRun(**v) for k, v in pending.runs.items()}
        retrains = dict(pending.retrains)
        key = jnp.asarray(pending.key, jnp.uint32)
    # an extended run (scalar resume --total-frames): its goal trains on, the same expert
    # with a fresh budget of what the new total leaves (scalar.algos.scalar.extend)
    goal_name, carried = extension(cfg, library, kb, total_frames, learner.derived)
    extending = carried is not None
    if extending and pending is None:
        runs[goal_name] = _SkillRun(analyzed=True)  # its first success was reviewed
        state = state.replace(key=jax.random.fold_in(state.key, total_frames))  # new worlds
    budget_spent = False
    resumed = bool(library.records) or library.params is not None or pending is not None
    prior_wall = float(run.status.get("wall_time_s") or 0.0) if resumed else 0.0
    began = time.perf_counter()
    curves = Curves(run, cfg.eval_every, resumed, run_frames)
    if curves.on:
        if resumed:
            run.truncate_evals(run_frames)
        curves.evaluator = ScalarEvaluator(
            cfg.env, learner.net, cfg.scalar.max_plan, cfg.eval_episodes
        )

    def status(state_name: str, **fields) -> None:
        run.set_status(
            state_name,
            frames=total_frames,
            total_frames=cfg.total_frames,
            frames_per_skill=cfg.frames_per_skill,
            skills_done=len(library.records),
            wall_time_s=prior_wall + time.perf_counter() - began,
            **curves.status(),
            **({"compilations": learner.trace_count} | fields),
        )

    while True:
        trained = library.trained - {goal_name} if extending else library.trained
        index, steps, is_goal = next_task(kb, cfg.goal, trained, cfg.scalar.max_plan, merge)
        if index is None:
            break
        target = steps[-1]
        skill_run = runs.setdefault(target.skill, _SkillRun())
        if skill_run.budget is None:
            skill_run.budget = _budget(cfg, learner.derived, total_frames, is_goal)
        if skill_run.budget <= skill_run.spent_updates:
            budget_spent = True  # --total-frames is used up before this skill could train
            break
        plan = PlanArrays.build([(ids[s.skill], s.n) for s in steps], cfg.scalar.max_plan)
        state = learner.set_task(state, table, plan, skill_run.budget)
        threshold = cfg.goal_success if is_goal else cfg.graduate_at
        tracker = SkillProgress(min_attempts=cfg.min_attempts)
        start, frames, target_frames = time.perf_counter(), 0, 0.0
        if pending is not None:
            if (pending.skill, pending.plan) != (target.skill, [(s.skill, s.n) for s in steps]):
                raise CheckpointError(
                    f"{run.path}/progress trains {pending.skill}, but the library's next "
                    f"task is {target.skill} (remove it to resume from the last finished skill)"
                )
            state = restore_state(run.path, state)
            if device_count(None) > 1:
                state = learner.place(state)
            tracker = SkillProgress(**pending.tracker)
            frames, target_frames = pending.frames, pending.target_frames
            start -= pending.skill_wall_s
            pending = None
        outcome = None
        for _ in range(skill_run.budget - skill_run.spent_updates):
            state, metrics = learner.update(state)
            metrics = jax.device_get(metrics)
            check_finite(metrics, skill_run.spent_updates + 1)
            tracker.add(metrics)
            analysis.episode_length = tracker.episode_length
            frames += learner.derived.frames_per_update
            skill_run.spent_updates += 1
            target_frames += float(metrics["target_frames"])
            record = _record(
                cfg, metrics, target.skill, steps, tracker, frames, total_frames + frames, start
            )
            record["skill_budget"] = skill_run.budget * learner.derived.frames_per_update
            for sink in sinks:
                sink.write(record)
            if progress:
                progress(record)
            if curves.due(total_frames + frames):
                goal_steps = make_plan(kb, cfg.goal, merge_ephemeral=merge).steps
                goal_plan = PlanArrays.build(
                    [(ids[s.skill], s.n) for s in goal_steps], cfg.scalar.max_plan
                )
                wall = prior_wall + time.perf_counter() - began
                args = (table, goal_plan, goal_steps)
                point = curves.evaluate(
                    state.params, total_frames + frames, wall, *args, headline=_goal
                )
                start += point["eval_s"]  # a skill's SPS and wall time leave evaluation out
            if cfg.analysis.enabled and not skill_run.analyzed and metrics["target_successes"] > 0:
                skill_run.analyzed = True
                context = {"success_rate": tracker.rate, "frames": frames}
                outcome = analysis.on_success(state, kb, steps, library.trained, context)
                if outcome.changed:
                    break
            if tracker.count >= cfg.min_attempts and tracker.rate >= threshold:
                break
            segment_end = is_goal and skill_run.spent_updates % learner.derived.num_updates == 0
            if (
                segment_end
                and cfg.analysis.enabled
                and skill_run.spent_updates < skill_run.budget
                and tracker.peak < cfg.analysis.failure_below
                and not tracker.rising
                and _may_revise(target.skill, library, cfg)
            ):
                # the goal takes what remains of --total-frames: it is reviewed for
                # failure after each frames_per_skill of it that never reached the failure
                # threshold and whose success rate did not rise, not only once all is
                # spent (a goal whose rate reached the threshold and dipped, or rose
                # below it, is learning: restarting it would discard that)
                context = {"success_rate": tracker.rate, "frames": frames}
                outcome = analysis.on_failure(state, kb, steps, context)
                if outcome.changed:
                    break
                outcome = None
            if segment_end:
                tracker.new_segment()
            if (
                cfg.checkpoint_every
                and skill_run.spent_updates % cfg.checkpoint_every == 0
                and skill_run.spent_updates < skill_run.budget
            ):
                checkpoint = SkillCheckpoint(
                    skill=target.skill,
                    plan=[(s.skill, s.n) for s in steps],
                    records=len(library.records),
                    kb=library.kb,
                    attempt_start_frames=total_frames,
                    frames=frames,
                    target_frames=target_frames,
                    skill_wall_s=time.perf_counter() - start,
                    tracker=asdict(tracker),
                    runs={k: asdict(v) for k, v in runs.items()},
                    retrains=dict(retrains),
                    key=np.asarray(key).tolist(),
                )
                write_progress(run.path, checkpoint, state)
                status("running")
        spent = skill_run.spent_updates >= skill_run.budget
        if (
            (outcome is None or not outcome.changed)
            and cfg.analysis.enabled
            and spent
            and tracker.rate < cfg.analysis.failure_below
        ):
            context = {"success_rate": tracker.rate, "frames": frames}
            outcome = analysis.on_failure(state, kb, steps, context)
        retrain = False
        unchanged = outcome is None or not outcome.changed
        if unchanged and spent and not is_goal and tracker.rate < threshold:
            # Algorithm 1: below graduation. Between the failure threshold and graduation,
            # analyse its successes and its failures (below it, failure analysis ran
            # above); if the spec stands, train it further (bounded)
            if cfg.analysis.enabled and tracker.rate >= cfg.analysis.failure_below:
                context = {"success_rate": tracker.rate, "frames": frames}
                outcome = analysis.on_success(state, kb, steps, library.trained, context)
                if not outcome.changed:
                    outcome = analysis.on_failure(state, kb, steps, context)
            unchanged = outcome is None or not outcome.changed
            if unchanged and retrains.get(target.skill, 0) < cfg.max_retrains:
                retrains[target.skill] = retrains.get(target.skill, 0) + 1
                retrain = True
        total_frames += frames
        if retrain:  # the same expert, a fresh budget and lr schedule
            runs[target.skill] = _SkillRun(analyzed=True)
            status("running")
            continue
        trained_spec = kb.skill(target.skill)
        if outcome is not None and _apply_outcome(outcome, trained_spec, library, cfg):
            kb = outcome.kb
            if outcome.target is not None:
                runs[target.skill] = _SkillRun()  # a fresh budget (the goal: what remains)
            if outcome.target is not None and not (
                cfg.reshape_keeps_expert and reward_only_change(trained_spec, outcome.target.spec)
            ):
                # discard the partly trained policy: fresh expert, same shapes (no
                # recompile); a reward-only revision too, unless reshape_keeps_expert
                key, sub = jax.random.split(key)
                params = learner.net.reset_expert(state.params, sub, ids[target.skill])
                if extending and target.skill == goal_name:
                    # an extended goal restarts: its old record no longer describes it
                    library.records = [r for r in library.records if r.skill != goal_name]
                    extending, carried = False, None
                state = state.replace(params=params)
            library.kb = kb.model_dump(mode="json")
            table = compile_skills(
                kb.skills,
                registry,
                max_skills=cfg.scalar.max_skills,
                health_regain=cfg.health_regain,
            )
            save_library(lib_path, library)
            clear_progress(run.path)
            status("running")
            continue
        record = SkillRecord(
            skill=target.skill,
            skill_id=ids[target.skill],
            n=target.n,
            plan=[(s.skill, s.n) for s in steps],
            frames=frames,
            wall_time_s=time.perf_counter() - start,
            success_rate=tracker.rate,
            graduated=tracker.rate >= cfg.graduate_at,
            target_frame_fraction=target_frames / max(frames, 1),
            restarts=restarts.get(target.skill, 0),
            retrains=retrains.get(target.skill, 0),
            reshapes=library.reshapes.get(target.skill, 0),
        )
        if extending and target.skill == goal_name:  # its record: both stretches, or the last
            library.records = [r for r in library.records if r.skill != goal_name]
            record = continued(carried, record) if carried is not None else record
            extending = False
        library.records.append(record)
        library.params = jax.device_get(state.params)  # a host copy: updates donate state
        save_library(lib_path, library)
        clear_progress(run.path)
        status("running")
    if curves.on and (curves.last is None or curves.last["frames"] < total_frames):
        goal_steps = make_plan(kb, cfg.goal, merge_ephemeral=merge).steps
        goal_plan = PlanArrays.build([(ids[s.skill], s.n) for s in goal_steps], cfg.scalar.max_plan)
        wall = prior_wall + time.perf_counter() - began
        args = (table, goal_plan, goal_steps)
        curves.evaluate(state.params, total_frames, wall, *args, headline=_goal)
    status("finished", compilations=learner.trace_count, budget_spent=budget_spent)
    return library


def _goal(result: dict) -> float:
    return result["goal_success"]["rate"]


def _apply_outcome(outcome, spec: SkillSpec, library: Library, cfg: TrainRunConfig) -> bool:
    """Fold an analysis outcome into ``outcome.kb``; True when the KB changed.

    A target revision counts against the skill's restart limit, or, when it changes
    the reward alone (``reward_only_change``), against ``max_reshapes``. Analysis
    refuses one past its limit (``_bound_reached``: logged, the skill trains on); one
    that reaches here past it all the same is dropped.
    """
    changed = bool(outcome.prerequisites)
    if outcome.target is not None and not _bound_reached(spec, outcome.target.spec, library, cfg):
        spent = _spent(spec, outcome.target.spec, library)
        spent[spec.skill_name] = spent.get(spec.skill_name, 0) + 1
        outcome.kb = replace_skill(outcome.kb, outcome.target.spec)
        changed = True
    else:
        outcome.target = None
    return changed


def _spent(old: SkillSpec, new: SkillSpec, library: Library) -> dict[str, int]:
    """The counts a revision old -> new is charged to: reshapes or restarts."""
    return library.reshapes if reward_only_change(old, new) else library.restarts


def _bound_reached(old: SkillSpec, new: SkillSpec, library: Library, cfg) -> str | None:
    """Why the skill in training may not be revised old -> new now, or None."""
    if reward_only_change(old, new):
        if library.reshapes.get(old.skill_name, 0) >= cfg.max_reshapes:
            return f"its reward was revised {cfg.max_reshapes} times (max_reshapes)"
        return None
    if library.restarts.get(old.skill_name, 0) >= cfg.max_restarts:
        return f"it was restarted {cfg.max_restarts} times (max_restarts)"
    return None


def _may_revise(skill: str, library: Library, cfg: TrainRunConfig) -> bool:
    """Whether a review of ``skill`` may still change its spec: a restart or a reshape
    is left (a goal's mid-budget reviews stop when neither is)."""
    return (
        library.restarts.get(skill, 0) < cfg.max_restarts
        or library.reshapes.get(skill, 0) < cfg.max_reshapes
    )


def _record(cfg, metrics, skill, steps, tracker, frames, total, start) -> dict:
    n = float(metrics["episodes"])
    per_step_done = np.asarray(metrics["step_done"])[: len(steps)]
    per_step_fail = np.asarray(metrics["step_failed"])[: len(steps)]
    tried = per_step_done + per_step_fail
    now = time.perf_counter()
    memory = {k: float(metrics[k]) for k in ("memory_restores", "masked_frac") if k in metrics}
    memory |= {k: int(metrics[k]) for k in RESERVE_COUNTERS if k in metrics}
    memory |= {"lr": float(metrics["lr"])} if "lr" in metrics else {}  # its schedule
    return memory | {
        "skill": skill,
        "plan": [f"{s.skill}({s.n})" for s in steps],
        "frames": total,
        "skill_frames": frames,
        "skill_budget": cfg.frames_per_skill,
        "total_budget": cfg.total_frames,
        "sps": frames / max(now - start, 1e-9),
        "success_rate": tracker.rate,
        "target_frame_fraction": float(metrics["target_frames"]) / float(metrics["frames"]),
        "step_success": [float(d / t) if t else None for d, t in zip(per_step_done, tried)],
        "episodes": int(n),
        "return_mean": float(metrics["return_sum"]) / n if n else None,
        "loss": {k: float(v) for k, v in metrics["loss"].items()},
    }
