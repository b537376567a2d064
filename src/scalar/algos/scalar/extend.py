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

The run's config.json holds the new total (so that a later plain ``scalar resume``
continues the extension) and, in ``extensions``, each raise: from which total, at how
many frames.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from scalar.algos.scalar.library import Library, SkillRecord
from scalar.experiments.rundir import RunDir, write_json_atomic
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
    status = run.status
    if total_frames == cfg.total_frames:
        return None  # the total it has: a plain resume
    if status.get("state") != "finished":
        done = f"{cfg.total_frames:,} frames" if cfg.total_frames else "its budgets"
        return f"it is not finished; resume it to its end ({done}) first, then extend it"
    spent = status.get("frames")
    if not isinstance(spent, int) or isinstance(spent, bool):
        return "its status.json records no frame count"
    if total_frames <= spent:
        return f"--total-frames {total_frames:,} is not above the {spent:,} frames it has spent"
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
    """Raise the run's total in config.json (atomically), noting the raise; the config."""
    config = run.config
    old = config.get("total_frames")
    if total_frames == old:
        return config
    raises = config.get("extensions")
    raises = list(raises) if isinstance(raises, list) else []
    raises.append({"from": old, "to": total_frames, "at_frames": run.status.get("frames")})
    config = {**config, "total_frames": total_frames, "extensions": raises}
    write_json_atomic(Path(run.path) / "config.json", config)
    return config
