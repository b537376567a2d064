"""Extending a SCALAR run past its ``--total-frames``: ``scalar resume RUN --total-frames N``.

A run's goal takes what remains of its total budget and trains until it reaches
``goal_success`` or the budget runs out, its learning rate annealing to 0 at the end. A
goal still learning when that happens (eat_plant's rate rises for millions of frames
after its first successes) is worth more frames. Extending the run raises its total:
the goal's expert trains on from the library (the same parameters; fresh worlds,
frontier and optimiser moments, as on any resume from a finished skill), with a fresh
budget of what the new total leaves and a learning-rate schedule that restarts over it,
as Algorithm 1's bounded retrain of a skill below graduation does. Its record
then counts the frames of both stretches. A goal that reached ``goal_success`` is done;
a run whose budget ran out before the goal trained goes on to train it.

config.json takes the new total and notes the raise (``scalar.experiments.extend``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from scalar.algos.scalar.library import Library, SkillRecord
from scalar.experiments.extend import budget_refusal, raise_budget
from scalar.experiments.rundir import RunDir
from scalar.planner import plan as make_plan
from scalar.rl.checkpoint import CheckpointError, read_meta
from scalar.skills import KnowledgeBase, parse_kb


def extension(cfg, library: Library, kb: KnowledgeBase, spent: int, derived):
    """(the goal's skill, its record when this run extends it, else None): the goal has
    trained, below ``goal_success``, and the total leaves at least one more update."""
    name = goal_skill(kb, cfg.goal, cfg.ephemeral_substitution)
    found = [r for r in library.records if r.skill == name]
    left = (cfg.total_frames or 0) - spent
    if not found or left < derived.frames_per_update or found[-1].success_rate >= cfg.goal_success:
        return name, None
    return name, found[-1]


def continued(old: SkillRecord, new: SkillRecord) -> SkillRecord:
    """The goal's record after an extension trained the same expert on."""
    return replace(
        new,
        frames=old.frames + new.frames,
        wall_time_s=old.wall_time_s + new.wall_time_s,
        target_frame_fraction=(
            old.target_frame_fraction * old.frames + new.target_frame_fraction * new.frames
        )
        / max(old.frames + new.frames, 1),
    )


def goal_skill(kb: KnowledgeBase, goal: str, merge: bool) -> str:
    """The skill that a run toward ``goal`` trains last."""
    return make_plan(kb, goal, merge_ephemeral=merge).steps[-1].skill


def extension_refusal(run: RunDir, cfg, total_frames: int) -> str | None:
    """Why ``run`` (its config parsed as ``cfg``) cannot be extended to ``total_frames``
    (None: it can)."""
    refusal = budget_refusal(run, cfg.total_frames, total_frames)
    if refusal is not None or run.status.get("state") != "finished":
        return refusal
    library = Path(run.path) / "library"
    if not library.exists():
        return None  # no skill trained yet: the run trains from the start
    try:
        meta = read_meta(library)
        target = goal_skill(parse_kb(meta["kb"]), cfg.goal, cfg.ephemeral_substitution)
        goal = [r for r in meta["records"] if r["skill"] == target]
        rate = float(goal[-1]["success_rate"]) if goal else None
    except (CheckpointError, KeyError, TypeError, ValueError) as err:  # planning errors too
        reason = (str(err).splitlines() or [""])[0][:200]
        return f"its library is unreadable ({type(err).__name__}: {reason})"
    if rate is not None and rate >= cfg.goal_success:
        return f"its goal already reached goal_success ({rate:.1%} >= {cfg.goal_success:.1%})"
    return None


def extend_config(run: RunDir, total_frames: int) -> dict:
    """Raise the run's ``total_frames`` in config.json; the config."""
    return raise_budget(run, "total_frames", total_frames)
