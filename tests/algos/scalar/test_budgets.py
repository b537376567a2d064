"""--total-frames: prerequisites take up to --frames-per-skill each, the goal what remains."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scalar.algos.scalar.curriculum import TrainRunConfig, train_scalar
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.review import AnalysisConfig
from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPOConfig

TRUE_KB = str(Path(__file__).parents[2] / "data" / "kb" / "classic_true_recipes.json")
PER_UPDATE = 8 * 16


def _run(tmp_path, total: int | None):
    ppo = PPOConfig(num_envs=8, num_steps=16, num_minibatches=2, hidden=16, update_epochs=1)
    cfg = TrainRunConfig(
        EnvConfig("classic"),
        ppo,
        ScalarConfig(max_skills=24, max_plan=4),
        goal="place_table",
        kb_path=TRUE_KB,
        frames_per_skill=4 * PER_UPDATE,
        total_frames=total,
        graduate_at=1.0,  # nothing graduates early: every budget is spent
        max_retrains=0,
        analysis=AnalysisConfig(enabled=False),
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
    goal = [r for r in records if r["skill"] == "Place Table"]
    if goal:  # the live view's budget is the skill's, the lr anneals over it
        assert goal[0]["skill_budget"] == frames[1] * PER_UPDATE
        assert goal[0]["total_budget"] == total
