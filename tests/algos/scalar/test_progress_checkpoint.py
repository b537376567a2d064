"""Mid-skill checkpoints: a SCALAR run interrupted inside a skill resumes from its last
checkpoint and trains exactly as the uninterrupted run does."""

import json

import jax
import numpy as np
import pytest
from scalar_tasks import FRAMES_PER_UPDATE, place_table_run

from scalar.algos.scalar.curriculum import _SkillRun, train_scalar
from scalar.algos.scalar.library import load_library
from scalar.algos.scalar.progress import SKILL_RUN_FIELDS, progress_path
from scalar.experiments.run_status import run_status
from scalar.experiments.rundir import RunDir
from scalar.experiments.sinks import JsonlSink
from scalar.rl.checkpoint import CheckpointError

UPDATES = 6
"""Per skill (Collect Wood, then Place Table): graduate_at 1.0 and no retrains, so each
spends exactly its budget."""


def _config(**fields):
    return place_table_run(
        UPDATES, graduate_at=1.0, max_retrains=0, checkpoint_every=2, seed=3, **fields
    )


class StopAfter:
    """A progress callback that interrupts the run after ``n`` updates (like Ctrl-C)."""

    def __init__(self, n: int):
        self.n, self.seen = n, 0

    def __call__(self, record: dict) -> None:
        self.seen += 1
        if self.seen == self.n:
            raise KeyboardInterrupt


def _metrics(run: RunDir) -> list[dict]:
    return run.read_metrics()


def test_a_run_stopped_mid_skill_resumes_from_its_checkpoint_exactly(tmp_path):
    cfg = _config()
    whole = RunDir.create(tmp_path / "whole", cfg.to_dict())
    expected = train_scalar(cfg, whole, [JsonlSink(whole)])

    cut = RunDir.create(tmp_path / "cut", cfg.to_dict())
    # the second skill's 5th update: its checkpoint at update 4 is the latest
    with pytest.raises(KeyboardInterrupt):
        train_scalar(cfg, cut, [JsonlSink(cut)], progress=StopAfter(UPDATES + 5))
    meta = json.loads((progress_path(cut.path) / "meta.json").read_text())
    assert meta["skill"] == "Place Table" and meta["frames"] == 4 * FRAMES_PER_UPDATE
    assert meta["records"] == 1
    # five updates of Place Table were logged; the fifth comes after the checkpoint
    assert len(_metrics(cut)) == UPDATES + 5

    seen = []
    resumed = train_scalar(cfg, cut, [JsonlSink(cut)], progress=seen.append)
    # only what came after the checkpoint is trained again
    assert len(seen) == UPDATES - 4
    assert [r["skill_frames"] for r in seen] == [5 * FRAMES_PER_UPDATE, 6 * FRAMES_PER_UPDATE]
    assert not progress_path(cut.path).exists()  # the library now holds it all

    # the same optimisation from the same envs and frontiers: identical parameters
    same = jax.tree.map(np.array_equal, expected.params, resumed.params)
    assert all(jax.tree.leaves(same))
    assert [r.frames for r in resumed.records] == [r.frames for r in expected.records]
    assert [r.success_rate for r in resumed.records] == [r.success_rate for r in expected.records]
    # the log has each update once, as the uninterrupted run's has
    drop = ("sps",)
    strip = [{k: v for k, v in r.items() if k not in drop} for r in _metrics(cut)]
    assert strip == [{k: v for k, v in r.items() if k not in drop} for r in _metrics(whole)]
    status = cut.status
    assert status["state"] == "finished" and status["compilations"] == 1
    assert run_status(cut.path)["checkpoint_frames"] is None


def test_a_checkpoint_of_an_older_library_is_ignored(tmp_path):
    """Written before the library's last save (a crash between the two): the library
    supersedes it and the run goes on from the skill boundary."""
    cfg = _config()
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    with pytest.raises(KeyboardInterrupt):  # Collect Wood's 3rd update: checkpoint at 2
        train_scalar(cfg, run, progress=StopAfter(3))
    stale = progress_path(run.path).with_name("stale")
    progress_path(run.path).rename(stale)
    with pytest.raises(KeyboardInterrupt):  # Place Table's 1st: Collect Wood is saved
        train_scalar(cfg, run, progress=StopAfter(UPDATES + 1))
    assert load_library(run.path / "library").trained == {"Collect Wood"}
    assert not progress_path(run.path).exists()
    stale.rename(progress_path(run.path))  # records: 0, the library has 1
    seen = []
    library = train_scalar(cfg, run, progress=seen.append)
    assert [r["skill"] for r in seen] == ["Place Table"] * UPDATES
    assert library.trained == {"Collect Wood", "Place Table"}


def test_a_damaged_checkpoint_stops_the_resume_and_is_kept(tmp_path):
    cfg = _config()
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    with pytest.raises(KeyboardInterrupt):
        train_scalar(cfg, run, progress=StopAfter(3))
    meta = progress_path(run.path) / "meta.json"
    good = json.loads(meta.read_text())
    hostile = [
        "{ not json",
        json.dumps(good | {"progress_format": 99}),
        json.dumps(good | {"runs": {"Collect Wood": 5}}),
        json.dumps(good | {"runs": {"Collect Wood": {"spent_updates": 2, "rm -rf": 1}}}),
        json.dumps(good | {"tracker": {"window": 8, "nope": 1}}),
        json.dumps(good | {"key": "abc"}),
        json.dumps(good | {"frames": None}),
        json.dumps({k: v for k, v in good.items() if k != "plan"}),
    ]
    for text in hostile:
        meta.write_text(text)
        with pytest.raises(CheckpointError, match="remove .*progress"):
            train_scalar(cfg, run)
        assert meta.read_text() == text  # nothing saved is deleted
    assert set(_SkillRun.__dataclass_fields__) == SKILL_RUN_FIELDS  # what a resume accepts
    # the state's arrays truncated: named, not a traceback from orbax
    meta.unlink()
    train_run = RunDir.create(tmp_path / "again", cfg.to_dict())
    with pytest.raises(KeyboardInterrupt):
        train_scalar(cfg, train_run, progress=StopAfter(3))
    state_dir = progress_path(train_run.path) / "state"
    for file in state_dir.rglob("*"):
        if file.is_file() and file.stat().st_size > 64:
            file.write_bytes(b"\0" * 16)
    with pytest.raises(CheckpointError, match="remove .*progress"):
        train_scalar(cfg, train_run)


def test_an_extension_stopped_mid_way_resumes_from_its_checkpoint_exactly(tmp_path):
    """scalar resume --total-frames, interrupted inside the goal's new stretch: the next
    resume goes on from its mid-skill checkpoint, as the uninterrupted extension does."""
    import shutil
    from dataclasses import replace

    from scalar.algos.scalar.extend import extend_config
    from scalar.algos.scalar.run_config import TrainRunConfig

    total = 2 * UPDATES * FRAMES_PER_UPDATE
    cfg = _config(total_frames=total, goal_success=1.01)
    base = RunDir.create(tmp_path / "base", cfg.to_dict())
    train_scalar(cfg, base, [JsonlSink(base)])
    base.release()
    for name in ("whole", "cut"):
        shutil.copytree(base.path, tmp_path / name)
    whole, cut = RunDir.open(tmp_path / "whole"), RunDir.open(tmp_path / "cut")
    more = TrainRunConfig.from_dict(extend_config(whole, total + UPDATES * FRAMES_PER_UPDATE))
    extend_config(cut, more.total_frames)
    expected = train_scalar(more, whole, [JsonlSink(whole)])
    with pytest.raises(KeyboardInterrupt):  # the extension's 3rd update: checkpoint at 2
        train_scalar(more, cut, [JsonlSink(cut)], progress=StopAfter(3))
    meta = json.loads((progress_path(cut.path) / "meta.json").read_text())
    assert (meta["skill"], meta["records"], meta["frames"]) == (
        "Place Table",
        2,
        2 * FRAMES_PER_UPDATE,
    )
    assert meta["attempt_start_frames"] == total
    seen = []
    resumed = train_scalar(more, cut, [JsonlSink(cut)], progress=seen.append)
    assert len(seen) == UPDATES - 2
    same = jax.tree.map(np.array_equal, expected.params, resumed.params)
    assert all(jax.tree.leaves(same))
    timeless = [[replace(r, wall_time_s=0.0) for r in lib.records] for lib in (resumed, expected)]
    assert timeless[0] == timeless[1]  # one goal record of both stretches, no more
    assert resumed.records[-1].frames == 2 * UPDATES * FRAMES_PER_UPDATE
    drop = ("sps",)
    strip = [{k: v for k, v in r.items() if k not in drop} for r in _metrics(cut)]
    assert strip == [{k: v for k, v in r.items() if k not in drop} for r in _metrics(whole)]


def test_a_checkpoint_written_before_the_discount_column_still_resumes(tmp_path):
    """Mid-skill checkpoints hold the skill table; one saved before SkillTable had its
    ``discount`` column resumes from where it was (the column comes from the table
    compiled from the same KB now), not from the last finished skill."""
    from scalar.rl.checkpoint import read_item, read_meta, write_checkpoint

    cfg = _config()
    cut = RunDir.create(tmp_path / "cut", cfg.to_dict())
    with pytest.raises(KeyboardInterrupt):
        train_scalar(cfg, cut, [JsonlSink(cut)], progress=StopAfter(UPDATES + 5))
    path = progress_path(cut.path)
    saved, meta = read_item(path, "state"), read_meta(path)
    del saved["table"]["discount"]
    meta.pop("format_version")
    write_checkpoint(path, {"state": saved}, meta)
    seen = []
    resumed = train_scalar(cfg, cut, [JsonlSink(cut)], progress=seen.append)
    assert len(seen) == UPDATES - 4  # from its update 4, as any checkpoint
    assert [r.skill for r in resumed.records] == ["Collect Wood", "Place Table"]
