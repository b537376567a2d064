"""--seeds N: independent seeds into RUN_DIR/seed-K/, resumed in order, aggregated by eval."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from scalar.cli.main import app
from scalar.experiments.seeds import aggregate, iqm_with_ci, read_seeds

runner = CliRunner()
TINY = ["--frames", "256", "--preset", "smoke", "--eval-every", "0"]


def _result(rates: dict[str, float]) -> dict:
    return {
        "policy": "p",
        "env": "classic",
        "episodes": 10,
        "achievements": {k: {"rate": v, "se": 0.0} for k, v in rates.items()},
    }


def test_aggregate_gives_mean_se_and_rliables_iqm():
    values = [0.2, 0.4, 0.6, 0.8]
    summary = aggregate([_result({"collect_wood": v}) for v in values], [0, 1, 2, 3], reps=500)
    wood = summary["rates"]["achievement/collect_wood"]
    assert wood["mean"] == pytest.approx(0.5)
    assert wood["se"] == pytest.approx(np.std(values, ddof=1) / math.sqrt(4))
    assert wood["iqm"] == pytest.approx(0.5)  # the middle two of four
    lo, hi = wood["iqm_ci"]
    assert 0.2 <= lo <= wood["iqm"] <= hi <= 0.8
    assert wood["per_seed"] == values and summary["seeds"] == [0, 1, 2, 3]
    # IQM trims the tails, the mean does not
    iqm, _, _ = iqm_with_ci(np.array([0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0]), reps=200)
    assert iqm == pytest.approx(0.5)


def test_seeds_train_resume_in_order_and_eval_aggregates(tmp_path):
    out = tmp_path / "seeds"
    result = runner.invoke(app, ["baseline", "ppo-fc", *TINY, "--seeds", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    spec = read_seeds(out)
    assert spec["seeds"] == [0, 1]
    for k in (0, 1):
        config = json.loads((out / f"seed-{k}" / "config.json").read_text())
        assert config["seed"] == k
        assert json.loads((out / f"seed-{k}" / "status.json").read_text())["state"] == "finished"
    # a seed that never began (as after a kill between seeds) is started by resume
    spec["seeds"].append(7)
    (out / "seeds.json").write_text(json.dumps(spec | {"count": 3}))
    result = runner.invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    assert "seed-0 (seed 0): finished, skipped" in result.output
    assert json.loads((out / "seed-2" / "config.json").read_text())["seed"] == 7
    result = runner.invoke(app, ["eval", str(out), "--episodes", "4", "--max-steps", "40"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "eval.json").read_text())
    per_seed = [json.loads((out / f"seed-{k}" / "eval.json").read_text()) for k in range(3)]
    wood = summary["rates"]["achievement/collect_wood"]
    assert wood["per_seed"] == [r["achievements"]["collect_wood"]["rate"] for r in per_seed]
    assert wood["mean"] == pytest.approx(np.mean(wood["per_seed"]))
    assert summary["seeds"] == [0, 1, 7] and summary["episodes_per_seed"] == 4


def test_an_unfinished_seed_is_named_and_nothing_is_evaluated(tmp_path):
    out = tmp_path / "seeds"
    assert runner.invoke(app, ["baseline", "ppo-fc", *TINY, "--seeds", "2", "--out", str(out)])
    status = out / "seed-1" / "status.json"
    status.write_text(json.dumps(json.loads(status.read_text()) | {"state": "interrupted"}))
    result = runner.invoke(app, ["eval", str(out), "--episodes", "2"])
    assert result.exit_code == 2 and "seeds not finished (seed-1)" in result.output
    assert not (out / "eval.json").exists()
    result = runner.invoke(app, ["baseline", "ppo-fc", *TINY, "--seeds", "0"])
    assert result.exit_code == 2 and "--seeds must be >= 1" in result.output


def test_seeds_in_one_program_resume_together_after_sigkill(tmp_path):
    out = tmp_path / "together"
    args = ["baseline", "ppo-fc", "--frames", str(8 * 16 * 6), "--preset", "smoke"]
    args += ["--eval-every", "0", "--checkpoint-every", "1", "--log-every", "1"]
    args += ["--seeds", "2", "--vmap-seeds", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "scalar.cli.main", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ.copy(),
    )
    ckpts = out / "seed-1" / "checkpoints"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if ckpts.is_dir() and len([p for p in ckpts.iterdir() if p.name[0] != "."]) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stdout.read()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    result = runner.invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    assert "2 seeds in one program" in result.output
    for k in (0, 1):
        run = out / f"seed-{k}"
        status = json.loads((run / "status.json").read_text())
        assert status["state"] == "finished" and status["frames"] == 8 * 16 * 6
        records = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        assert [r["update"] for r in records] == [1, 2, 3, 4, 5, 6]  # no update twice
    result = runner.invoke(app, ["baseline", "ppo-fc", *TINY, "--vmap-seeds"])
    assert result.exit_code == 2 and "--vmap-seeds needs --seeds" in result.output
