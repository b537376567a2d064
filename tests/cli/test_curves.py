"""Curves during training: evals.jsonl from fresh-world evaluations, baseline and SCALAR."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from scalar.algos.scalar.curriculum import train_scalar
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.review import AnalysisConfig
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.cli.main import app
from scalar.envs.craftax import EnvConfig
from scalar.experiments.curves import Curves, default_eval_every
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPO_SMOKE

runner = CliRunner()
TRUE_KB = str(Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json")


def _evals(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "evals.jsonl").read_text().splitlines()]


def test_a_baseline_writes_a_point_every_n_frames(tmp_path):
    run = tmp_path / "ppo"
    args = ["baseline", "ppo-fc", "--frames", "1024", "--preset", "smoke"]
    args += ["--eval-every", "512", "--eval-episodes", "4", "--out", str(run)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    points = _evals(run)
    assert [p["frames"] for p in points] == [512, 1024]
    for p in points:
        assert p["episodes"] == 4 and 0 < p["eval_share"] < 1 and p["eval_s"] > 0
        assert set(p["achievements"]["collect_wood"]) == {"rate", "se"}
        assert p["headline"] >= 0  # Crafter's score
    assert points[1]["elapsed_s"] > points[0]["elapsed_s"]
    status = json.loads((run / "status.json").read_text())
    assert status["eval_points"] == 2 and status["last_eval"]["frames"] == 1024
    assert json.loads((run / "config.json").read_text())["eval_every"] == 512


def test_resume_keeps_the_points_before_its_checkpoint(tmp_path):
    run = RunDir.create(tmp_path / "run", {"algo": "ppo-fc"})
    for frames in (512, 1024, 1536, 2048):
        run.append_eval({"frames": frames, "eval_s": 1.0, "headline": frames})
    run.truncate_evals(1024)  # a resume from the checkpoint at 1,024 frames
    curves = Curves(run, 512, resume=True, frames=1024)
    assert [r["frames"] for r in run.read_evals()] == [512, 1024]
    assert curves.points == 2 and curves.eval_s == 2.0 and curves.next == 1536
    assert not curves.due(1024) and curves.due(1536)
    assert curves.status()["last_eval"] == {"frames": 1024, "headline": 1024}
    assert Curves(run, 0, resume=False, frames=0).status() == {}
    assert default_eval_every(2_000_000) == 125_000 and default_eval_every(5) == 1


def test_scalar_curves_follow_the_goal_plan_with_its_step_rates(tmp_path):
    cfg = TrainRunConfig(
        EnvConfig("classic"),
        PPO_SMOKE,
        ScalarConfig(),  # what ``scalar train --preset smoke`` runs: one compiled program
        goal="place_table",
        kb_path=TRUE_KB,
        frames_per_skill=8 * 16 * 4,
        analysis=AnalysisConfig(enabled=False),
        eval_every=8 * 16 * 2,
        eval_episodes=4,
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    train_scalar(cfg, run)
    points = _evals(run.path)
    status = json.loads((run.path / "status.json").read_text())
    frames = [p["frames"] for p in points]
    assert frames == sorted(set(frames)) and frames[-1] == status["frames"]
    assert all(f % 256 == 0 for f in frames[:-1]) and len(points) >= 2
    for p in points:
        assert p["plan"] == ["Collect Wood(2)", "Place Table(1)"]
        assert set(p["step_success"]) == {"1. Collect Wood(2)", "2. Place Table(1)"}
        assert p["headline"] == p["goal_success"]["rate"]
    assert status["compilations"] == 1 and status["eval_points"] == len(points)
    assert TrainRunConfig.from_dict(run.config).eval_every == 256
