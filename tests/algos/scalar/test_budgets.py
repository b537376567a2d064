"""--total-frames: prerequisites take up to --frames-per-skill each, the goal what remains."""

from __future__ import annotations

import json

import pytest
from scalar_tasks import FRAMES_PER_UPDATE as PER_UPDATE
from scalar_tasks import place_table_run

from scalar.algos.scalar.curriculum import train_scalar
from scalar.experiments.rundir import RunDir


def _run(tmp_path, total: int | None):
    # every budget is spent once: no rate counts before 10**9 attempts, so nothing
    # stops early; each skill graduates at the end (0 is the mark), the goal at
    # graduate_at although it trains toward a goal_success it cannot reach
    cfg = place_table_run(
        4, total_frames=total, graduate_at=0.0, goal_success=1.01, min_attempts=10**9
    )
    run = RunDir.create(tmp_path / f"run-{total}", cfg.to_dict())
    library = train_scalar(cfg, run)
    status = json.loads((run.path / "status.json").read_text())
    return library, status, run.read_metrics()


@pytest.mark.parametrize(
    "total, frames, spent",
    [(None, [4, 4], False), (5 * PER_UPDATE, [4, 1], False), (3 * PER_UPDATE, [3], True)],
)
def test_the_goal_takes_what_the_total_leaves(tmp_path, total, frames, spent):
    library, status, records = _run(tmp_path, total)
    assert [r.frames for r in library.records] == [f * PER_UPDATE for f in frames]
    assert status["frames"] == sum(frames) * PER_UPDATE and status["budget_spent"] is spent
    assert status["total_frames"] == total and status["compilations"] == 1
    assert all(r.graduated and r.retrains == 0 for r in library.records)
    goal = [r for r in records if r["skill"] == "Place Table"]
    if goal:  # the live view's budget is the skill's, the lr anneals over it
        assert goal[0]["skill_budget"] == frames[1] * PER_UPDATE
        assert goal[0]["total_budget"] == total
