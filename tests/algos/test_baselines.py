"""Every registered baseline on real Craftax through the same host loop: a run directory,
a crash and a resume, a checkpoint that rebuilds its policy, and ``scalar eval``."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from typer.testing import CliRunner

from scalar.algos import REGISTRY, get_algorithm, names
from scalar.cli.main import app
from scalar.envs.craftax import EnvConfig
from scalar.experiments.baseline import BaselineRunConfig, _resume_point, train_baseline
from scalar.experiments.rundir import RunDir
from scalar.rl.checkpoint import read_item, state_dict

runner = CliRunner()
BASELINES = names("baseline")
FRAMES = 12 * 8 * 16
"""12 updates at the smoke preset (8 envs x 16 steps), the size of every test's runs."""


def test_every_registry_entry_loads_with_paper_cpu_and_smoke_presets():
    for name, entry in REGISTRY.items():
        algorithm = get_algorithm(name)
        assert algorithm.name == name
        assert {"paper", "cpu", "smoke"} <= set(algorithm.presets)
        if entry.kind == "baseline":
            assert algorithm.make_learner and algorithm.make_policy and algorithm.network_type
    assert get_algorithm("PPO_FC").name == "ppo-fc"


def test_baseline_help_lists_the_registry():
    result = runner.invoke(app, ["baseline", "--help"])
    assert result.exit_code == 0
    for name in BASELINES:
        assert name in result.output
    result = runner.invoke(app, ["baseline", "ppo-xyz"])
    assert result.exit_code == 2 and "unknown algorithm 'ppo-xyz'" in result.output
    result = runner.invoke(app, ["baseline", "ppo-fc", "--set", "lr=fast"])
    assert result.exit_code == 2 and "lr must be a float" in result.output
    result = runner.invoke(app, ["baseline", "ppo-fc", "--set", "lr=nan"])
    assert result.exit_code == 2 and "lr must be a finite number" in result.output
    result = runner.invoke(app, ["baseline", "ppo-fc", "--set", "warp=9"])
    assert result.exit_code == 2 and "no field 'warp'" in result.output


def test_runs_that_differ_only_in_frames_share_one_program():
    """The frame budget enters the update as data (the lr anneal's and ε's horizon in
    the state), so a baseline at other ``--frames`` (an experiment's PPO-FC at the
    frames SCALAR used) finds its program compiled instead of compiling anew."""
    algorithm = get_algorithm("ppo-fc")
    config = algorithm.preset("smoke")
    env = _env()
    programs, horizons = set(), []
    for frames in (FRAMES, 5 * FRAMES):
        learner = algorithm.make_learner(env, config, frames)
        state = learner.init(jax.random.PRNGKey(0))
        horizons.append(float(state.horizon))
        programs.add(hash(learner.update.lower(state).as_text()))
    assert horizons == [12.0, 60.0]
    assert len(programs) == 1


class Crash(RuntimeError):
    pass


@pytest.mark.parametrize("algo", BASELINES)
def test_a_crash_marks_the_run_failed_and_resume_restores_the_saved_state(algo, tmp_path):
    algorithm = get_algorithm(algo)
    config = algorithm.preset("smoke")
    cfg = BaselineRunConfig(
        algo, EnvConfig("classic"), config, frames=FRAMES, seed=1, checkpoint_every=2
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())

    def crash_at_third(record):
        if record["update"] == 3:
            raise Crash

    with pytest.raises(Crash):
        train_baseline(cfg, run, sinks=[_Jsonl(run)], progress=crash_at_third)
    status = run.status
    assert status["state"] == "failed" and "Crash" in status["error"]
    ckpt = run.latest_checkpoint()
    assert ckpt.name == "00000002"
    # what a resume starts from is exactly what was saved (envs aside)
    learner = algorithm.make_learner(_env(), config, cfg.frames)
    template = learner.init(jax.random.PRNGKey(9))
    restored, update = _resume_point(run, template)
    saved = read_item(ckpt, "state")
    assert update == 2 and int(restored.update_step) == 2
    got = state_dict(restored.replace(runner=None))
    assert {"params", "opt_state", "key"} <= set(saved)
    for part in set(saved) - {"runner"}:  # aux: RND's predictor, normalisers; PQN's batch stats
        leaves, want = jax.tree.leaves(got[part]), jax.tree.leaves(saved[part])
        assert len(leaves) == len(want)
        for a, b in zip(leaves, want):
            np.testing.assert_array_equal(a, b)

    assert [r["update"] for r in run.read_metrics()] == [1, 2, 3]


def _env():
    from scalar.envs.craftax import CraftaxEnv

    return CraftaxEnv(EnvConfig("classic"))


class _Jsonl:
    def __init__(self, run):
        self.run = run

    def write(self, record):
        self.run.append_metrics(record)

    def close(self):
        pass


@pytest.mark.parametrize("algo", BASELINES)
def test_sigkill_then_resume(algo, tmp_path):
    out = tmp_path / algo
    flags = f"--frames {FRAMES} --preset smoke"
    flags += f" --checkpoint-every 2 --log-every 1 --out {out}"
    flags += " --eval-every 0"  # curves and their resume: tests/cli/test_curves.py
    args = [sys.executable, "-m", "scalar.cli.main", "baseline", algo, *flags.split()]
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy()
    )
    deadline = time.time() + 300
    ckpts = out / "checkpoints"
    while time.time() < deadline and proc.poll() is None:
        if ckpts.is_dir() and any(not p.name.startswith(".") for p in ckpts.iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.stdout.read()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert json.loads((out / "status.json").read_text())["state"] == "running"
    result = runner.invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "finished" and status["frames"] == 12 * 8 * 16
    assert status["compilations"] == 1
    updates = [json.loads(x)["update"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert updates == list(range(1, 13))
    result = runner.invoke(app, ["eval", str(out), "--episodes", "2", "--max-steps", "20"])
    assert result.exit_code == 0, result.output
    report = json.loads((out / "eval.json").read_text())
    assert report["policy"] == f"{algo}@{12 * 8 * 16}" and report["episodes"] == 2


@pytest.mark.parametrize("algo", ["ppo-fc", "pqn"])
def test_a_finished_baseline_extended_follows_the_new_total(algo, tmp_path):
    """scalar resume RUN --total-frames N on a finished baseline: it trains on from its
    last checkpoint to N, its lr (and PQN's ε) on the schedule of a run configured for N
    from the update it reached; config.json notes the raise."""
    algorithm = get_algorithm(algo)
    cfg = BaselineRunConfig(algo, EnvConfig("classic"), algorithm.preset("smoke"), frames=FRAMES)
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    train_baseline(cfg, run, sinks=[_Jsonl(run)])
    run.release()
    first = run.read_metrics()
    for frames, why in [(FRAMES, "has finished its"), (FRAMES - 1, "is not above the")]:
        result = runner.invoke(app, ["resume", str(run.path), "--total-frames", str(frames)])
        assert result.exit_code == 2 and why in result.output, result.output
    result = runner.invoke(app, ["resume", str(run.path), "--total-frames", str(2 * FRAMES)])
    assert result.exit_code == 0, result.output
    status, metrics = run.status, run.read_metrics()
    assert (status["state"], status["frames"], status["update"]) == ("finished", 2 * FRAMES, 24)
    assert [r["update"] for r in metrics] == list(range(1, 25)) and metrics[:12] == first
    config = json.loads((run.path / "config.json").read_text())
    assert config["frames"] == 2 * FRAMES and config["derived"]["num_updates"] == 24
    assert config["extensions"] == [{"from": FRAMES, "to": 2 * FRAMES, "at_frames": FRAMES}]
    lr = [r["train"]["lr"] for r in metrics]
    base = lr[0]  # update 1's, at step 0; update k's is base * (1 - (k - 1) / horizon)
    assert lr[11] == pytest.approx(base * (1 - 11 / 12), rel=1e-5)
    assert lr[12] == pytest.approx(base * (1 - 12 / 24), rel=1e-5)
    assert lr[23] == pytest.approx(base * (1 - 23 / 24), rel=1e-5)
    assert run.latest_checkpoint().name == "00000024"
