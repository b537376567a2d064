"""Mid-skill checkpoints of a SCALAR run: ``scalar resume`` loses at most a few minutes.

The library (``library.py``) is saved at skill boundaries only, and a goal skill trains
for most of a run's budget (the diamond goal: 8M of 20M frames, over half an hour on a
laptop CPU). Every ``checkpoint_every`` updates the curriculum also writes
RUN_DIR/progress/ with the one checkpoint writer::

    progress/
      meta.json   the host's bookkeeping of the skill in training (below)
      state/      the whole learner state: parameters, optimiser moments, RNG key,
                  update count, every env and its saved frontier (and a memory)

A resume restores the learner state exactly and the host's counters with it, so it
continues the same optimisation from the same envs and frontiers. The checkpoint
belongs to one version of the library: it names the records and the KB it was
written against, and is ignored once the library has moved on (a skill finished, a
spec was revised), which is also when the curriculum deletes it.
"""

from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import jax

from scalar.algos.scalar.tasks import SkillProgress
from scalar.rl.checkpoint import (
    CheckpointError,
    read_item,
    read_meta,
    resolve,
    restore_into,
    state_dict,
    write_checkpoint,
)

PROGRESS_FORMAT = 1
PROGRESS_DIR = "progress"
SKILL_RUN_FIELDS = {"spent_updates", "analyzed", "budget"}
"""The curriculum's per-skill budget bookkeeping, as saved."""


@dataclass
class SkillCheckpoint:
    """What the host knew of the skill in training when the checkpoint was written."""

    skill: str
    plan: list[tuple[str, int]]
    """The chain it trains with, target last."""
    records: int
    """Skills in the library when written: a checkpoint of an older library is stale."""
    kb: dict
    """The library's KB when written (the same test, for revisions)."""
    attempt_start_frames: int
    """The run's frames when this attempt at the skill began."""
    frames: int
    """Frames of this attempt so far."""
    target_frames: float
    skill_wall_s: float
    """Wall time of this attempt so far, evaluations left out."""
    tracker: dict
    """The skill's ``SkillProgress`` fields."""
    runs: dict[str, dict]
    """Every skill's budget bookkeeping (``_SkillRun`` fields)."""
    retrains: dict[str, int]
    key: list[int]
    """The host's PRNG key (fresh experts of revised skills)."""
    extra: dict = field(default_factory=dict)

    @property
    def run_frames(self) -> int:
        return self.attempt_start_frames + self.frames


def progress_path(run_path: Path) -> Path:
    return Path(run_path) / PROGRESS_DIR


def write_progress(run_path: Path, ckpt: SkillCheckpoint, state: Any) -> None:
    """Write (replace) the run's mid-skill checkpoint atomically."""
    meta = {"algo": "scalar", "progress_format": PROGRESS_FORMAT, **asdict(ckpt)}
    host = jax.device_get(state)
    write_checkpoint(progress_path(run_path), {"state": state_dict(host)}, meta)


def clear_progress(run_path: Path) -> None:
    """Delete the checkpoint (the library now holds everything it held)."""
    path = progress_path(run_path)
    shutil.rmtree(path, ignore_errors=True)
    for aside in path.parent.glob(f".old-{PROGRESS_DIR}-*"):
        shutil.rmtree(aside, ignore_errors=True)


def read_progress(run_path: Path, records: int, kb: dict) -> SkillCheckpoint | None:
    """The checkpoint written against this library (``records`` skills, ``kb``), None
    when there is none or it is stale. CheckpointError when it is there but unreadable:
    the caller stops rather than train over it (deleting RUN_DIR/progress resumes from
    the last finished skill instead)."""
    path = progress_path(run_path)
    if not resolve(path).exists():
        return None
    hint = f"(remove {path} to resume from the last finished skill)"
    try:
        meta = read_meta(path)
    except CheckpointError as err:
        raise CheckpointError(f"{err} {hint}") from None
    if meta.get("progress_format") != PROGRESS_FORMAT:
        raise CheckpointError(
            f"{path}: progress format {meta.get('progress_format')!r} unsupported {hint}"
        )
    names = SkillCheckpoint.__dataclass_fields__
    try:
        ckpt = SkillCheckpoint(**{k: v for k, v in meta.items() if k in names})
        ckpt.plan = [(str(s), int(n)) for s, n in ckpt.plan]
        ckpt.key = [int(x) for x in ckpt.key]
        ckpt.records = int(ckpt.records)
        ckpt.attempt_start_frames = int(ckpt.attempt_start_frames)
        if not all(isinstance(v, dict) for v in (ckpt.tracker, ckpt.runs, ckpt.retrains)):
            raise TypeError("tracker, runs and retrains must be objects")
        SkillProgress(**ckpt.tracker)
        for name, skill_run in ckpt.runs.items():
            if not isinstance(skill_run, dict) or not set(skill_run) <= SKILL_RUN_FIELDS:
                raise TypeError(f"runs[{name!r}] must be an object of {sorted(SKILL_RUN_FIELDS)}")
        ckpt.retrains = {str(k): int(v) for k, v in ckpt.retrains.items()}
        ckpt.frames, ckpt.target_frames = int(ckpt.frames), float(ckpt.target_frames)
        ckpt.skill_wall_s = float(ckpt.skill_wall_s)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: unreadable progress ({err}) {hint}") from None
    if ckpt.records != records or ckpt.kb != kb:
        return None  # written before the library's last save: that save supersedes it
    return ckpt


def restore_state(run_path: Path, template: Any) -> Any:
    """The saved learner state in ``template``'s structure (every shape checked)."""
    path = progress_path(run_path)
    hint = f"(remove {path} to resume from the last finished skill)"
    try:
        saved = read_item(path, "state")
        if isinstance(saved, dict) and isinstance(saved.get("table"), dict):
            # the table is compiled from the KB the checkpoint was written against: a
            # column added since (``discount``) is taken from the one compiled now
            for name, column in state_dict(jax.device_get(template.table)).items():
                saved["table"].setdefault(name, column)
        restored = restore_into(template, saved, str(path))
    except CheckpointError as err:
        raise CheckpointError(f"{err} {hint}") from None
    return jax.tree.map(lambda t, x: jax.numpy.asarray(x, dtype=t.dtype), template, restored)
