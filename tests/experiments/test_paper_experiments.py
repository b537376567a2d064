"""``scalar experiment``: the paper's experiments as commands (issue 12).

The definitions are checked without running anything; then every experiment runs at
``--scale smoke`` end to end (real Craftax-Classic, real runs in child processes), and a
rerun of a finished experiment skips all its runs.
"""

from __future__ import annotations

import json
import os
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from scalar.cli.main import app
from scalar.experiments.paper import EXPERIMENTS, SCALES, Setting, experiment_scale
from scalar.experiments.runner import ExperimentError, cell_state, run_experiment, waves


@pytest.mark.parametrize("scale", list(SCALES))
@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_every_experiment_has_distinct_cells_at_every_scale(name, scale):
    cells = EXPERIMENTS[name].cells(Setting("classic", SCALES[scale]))
    keys = [c.key for c in cells]
    assert len(keys) == len(set(keys)) and cells
    for cell in cells:
        assert cell.argv[0] in ("train", "baseline")
        assert "--out" not in cell.argv and "--seeds" not in cell.argv
        if cell.frames_like:  # a baseline at equal frames runs after what it matches
            assert cell.frames_like in keys and "--frames" not in cell.argv
    flat = [c.key for wave in waves(cells) for c in wave]
    assert sorted(flat) == sorted(keys)
    if scale == "paper":
        train = next(c for c in cells if c.argv[0] == "train")
        argv = " ".join(train.argv)
        assert "--preset paper" in argv and "--frames-per-skill 100000000" in argv
        assert "--total-frames 1000000000" in argv


def test_table_2_has_its_three_columns_per_variant():
    cells = EXPERIMENTS["recipes"].cells(Setting("classic", SCALES["paper"]))
    rows = {c.labels["row"] for c in cells}
    assert rows == {
        "none",
        "iron_pickaxe_2_iron",
        "iron_pickaxe_2_wood",
        "iron_sword_3_iron",
        "table_3_wood",
    }
    columns = {c.labels["column"] for c in cells}
    assert columns == {"SCALAR + analysis", "SCALAR (--no-analysis)", "PPO-FC at equal frames"}
    # a comma in a column label means several columns (Table 1's goals): one column each
    assert not any("," in column for column in columns)
    changed = [c for c in cells if c.labels["row"] == "table_3_wood"]
    assert all("--recipes table_3_wood" in shlex.join(c.argv) for c in changed)


def test_bad_requests_are_one_line_errors(tmp_path):
    runner = CliRunner()
    for args, message in [
        (["experiment", "tables"], "unknown experiment"),
        (["experiment", "reset", "--scale", "huge"], "--scale must be one of"),
        (["experiment", "reset", "--executor", "slurm"], "--executor must be local or ray"),
        (["experiment", "reset", "--seeds", "0"], "--seeds must be >= 1"),
    ]:
        result = runner.invoke(app, [*args, "--out", str(tmp_path / "x")])
        assert result.exit_code == 2 and message in result.output, result.output
    # a directory that holds another experiment is refused, never mixed
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "experiment.json").write_text(
        json.dumps({"experiment": "sharing", "env": "classic", "scale": "smoke"})
    )
    with pytest.raises(ExperimentError, match="choose another --out"):
        run_experiment("reset", Setting("classic", SCALES["smoke"]), tmp_path / "other")
    (tmp_path / "stray").mkdir()
    (tmp_path / "stray" / "notes.txt").write_text("mine")
    with pytest.raises(ExperimentError, match="not an experiment"):
        run_experiment("reset", Setting("classic", SCALES["smoke"]), tmp_path / "stray")


def test_frames_per_skill_and_eval_every_resize_a_scale(tmp_path, monkeypatch):
    """--frames-per-skill and --eval-every reach every run of the experiment, are
    recorded, and a rerun that asks for other sizes is refused."""
    from scalar.experiments import runner as runner_mod

    def run_nothing(cells, *args, **kwargs):
        raise ExperimentError("stopped before its first run")

    monkeypatch.setattr(runner_mod, "run_local", run_nothing)
    cli = CliRunner()
    out = tmp_path / "exp"
    args = ["experiment", "reset", "--scale", "cpu", "--out", str(out)]
    result = cli.invoke(app, [*args, "--frames-per-skill", "500000", "--eval-every", "0"])
    assert result.exit_code == 2 and "stopped before its first run" in result.output
    spec = json.loads((out / "experiment.json").read_text())
    assert spec["frames_per_skill"] == 500_000 and spec["eval_every"] == 0
    for cell in spec["cells"]:
        argv = " ".join(cell["argv"])
        assert "--frames-per-skill 500000" in argv and "--eval-every 0" in argv
    result = cli.invoke(app, [*args, "--frames-per-skill", "400000", "--eval-every", "0"])
    assert result.exit_code == 2 and "frames_per_skill=500000, not 400000" in result.output
    result = cli.invoke(app, [*args, "--frames-per-skill", "0"])
    assert result.exit_code == 2 and "--frames-per-skill must be >= 1" in result.output
    result = cli.invoke(app, [*args, "--total-frames", "0"])
    assert result.exit_code == 2 and "--total-frames must be >= 1" in result.output
    result = cli.invoke(app, [*args, "--eval-every", "-1"])
    assert result.exit_code == 2 and "--eval-every must be >= 0" in result.output


EVERY = os.environ.get("SCALAR_TEST_EXPERIMENTS") == "all"
"""``make test-experiments``: every experiment at smoke scale (about 30 runs, each a
child process that traces Craftax anew: too long for ``make test``, which runs
``analysis`` end to end, a rerun, a resume, and ``analysis`` again on Ray)."""


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            n,
            marks=[]
            if EVERY or n == "analysis"
            else [pytest.mark.skip(reason="make test-experiments runs every experiment")],
        )
        for n in EXPERIMENTS
    ],
)
def test_every_experiment_runs_at_smoke_scale(name, tmp_path):
    exp_dir = tmp_path / name
    said = []
    results = run_experiment(name, Setting("classic", SCALES["smoke"]), exp_dir, say=said.append)
    cells = EXPERIMENTS[name].cells(Setting("classic", SCALES["smoke"]))
    assert len(results["cells"]) == len(cells)
    for cell in results["cells"]:
        assert cell_state(exp_dir / cell["dir"]) == "finished"
        assert cell["values"], cell["key"]  # every cell has its table value
        for value in cell["values"].values():
            assert 0.0 <= value["mean"] <= 1.0
        if cell["kind"] == "scalar":
            assert cell["compilations"] == [1]
            assert "frames_on_target" in cell
    for name_ in ("results.json", "table.md", "table.csv"):
        assert (exp_dir / name_).is_file()
    assert json.loads((exp_dir / "results.json").read_text())["experiment"] == name
    assert results["figures"] and all((exp_dir / p).is_file() for p in results["figures"])
    table = (exp_dir / "table.md").read_text()
    assert all(c.labels["row"] in table for c in cells)
    if name == "recipes":  # PPO-FC ran at the frames SCALAR + analysis used
        for variant in ("none", "table_3_wood"):
            scalar = next(c for c in results["cells"] if c["key"] == f"{variant}/scalar")
            ppo = json.loads((exp_dir / "runs" / f"{variant}/ppo-fc" / "config.json").read_text())
            assert ppo["frames"] == int(scalar["frames"]["mean"])
    if name == "analysis":
        cell = next(c for c in results["cells"] if c["key"] == "analysis")
        assert cell["resources"]["prior"] and "resources.svg" in " ".join(results["figures"])
    if name == "reset":
        assert "figures/frames_on_target.png" in results["figures"]
    if name == "analysis":
        # a rerun skips every finished run
        said.clear()
        run_experiment(name, Setting("classic", SCALES["smoke"]), exp_dir, say=said.append)
        assert not [s for s in said if s.endswith(("start", "resume", "evaluate"))]
        interrupted_cell_is_resumed(exp_dir)


def interrupted_cell_is_resumed(exp_dir):
    """A run that died mid-way (its status says running, nobody holds its lock) is
    continued by ``scalar resume``, not made again: its first skill stays."""
    setting = Setting("classic", SCALES["smoke"])
    run = exp_dir / "runs" / "no-analysis"
    status = json.loads((run / "status.json").read_text())
    # as if killed during its second skill: the first skill's library stays
    meta = json.loads((run / "library" / "meta.json").read_text())
    meta["records"] = meta["records"][:1]
    (run / "library" / "meta.json").write_text(json.dumps(meta))
    (run / "status.json").write_text(json.dumps({**status, "state": "running"}))
    os.remove(run / "eval.json")
    said = []
    run_experiment("analysis", setting, exp_dir, say=said.append)
    assert "no-analysis: resume" in said and "analysis: start" not in said
    assert cell_state(run) == "finished"
    assert [
        r["skill"] for r in json.loads((run / "library" / "meta.json").read_text())["records"]
    ] == [r["skill"] for r in meta["records"]] + ["Place Table"]


@pytest.mark.slow
def test_on_ray_a_killed_run_is_resumed_from_its_directory(tmp_path):
    """--executor ray on a local cluster: one Ray task per cell; the run of one cell is
    killed (SIGKILL) after its first skill is saved, and the task resumes it."""
    import dataclasses
    import signal
    import threading
    import time

    ray = pytest.importorskip("ray")
    scale = dataclasses.replace(SCALES["smoke"], frames_per_skill=128 * 24)
    setting = Setting("classic", scale)
    exp_dir = tmp_path / "exp"
    victim = exp_dir / "runs" / "no-analysis"
    killed: list[int] = []

    finished = threading.Event()

    def kill_after_first_skill():
        while not finished.is_set() and not killed:
            meta = victim / "library" / "meta.json"
            try:
                first = meta.exists() and len(json.loads(meta.read_text())["records"]) == 1
            except (OSError, ValueError, KeyError):
                first = False
            if first:
                for pid in os.listdir("/proc"):
                    try:
                        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                    except (OSError, ValueError):
                        continue
                    if b"train" in cmd and str(victim).encode() in cmd:
                        os.kill(int(pid), signal.SIGKILL)
                        killed.append(int(pid))
                        return
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_after_first_skill, daemon=True)
    watcher.start()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        results = run_experiment("analysis", setting, exp_dir, executor="ray", say=lambda _: None)
    finally:
        finished.set()
        ray.shutdown()
    watcher.join(timeout=5)
    assert killed, "the run finished before it could be killed"
    log = (exp_dir / "logs" / "no-analysis.log").read_text()
    assert "$ scalar resume" in log  # continued from its directory, not created again
    assert log.count("$ scalar train") == 1
    assert cell_state(victim) == "finished"
    records = json.loads((victim / "library" / "meta.json").read_text())["records"]
    assert [r["skill"] for r in records] == ["Collect Wood", "Place Table"]
    assert all(c["values"] for c in results["cells"])


def test_survival_at_cpu_scale_gives_eat_plant_its_wait(tmp_path, monkeypatch):
    """At the cpu scale's 1M frames per skill and no total, Eat Plant's goal would stop
    after 1M frames, long before its ~600-step wait is learnt (docs/results.md: 0% to
    13M). The survival experiment carries its own cpu budget, that of the eat_plant
    runs in docs/results.md; the command line's sizes still override it, and
    --total-frames is recorded like the other sizes."""
    cells = EXPERIMENTS["survival"].cells(Setting("classic", experiment_scale("survival", "cpu")))
    assert {c.key for c in cells} == {"survival-first", "survival-exhausted"}
    for cell in cells:
        argv = shlex.join(cell.argv)
        assert "--goal eat_plant" in argv and "--max-active 12" in argv
        assert "--total-frames 20000000" in argv and "--frames-per-skill 2000000" in argv
        assert "--eval-every 1000000" in argv and "--no-ephemeral-substitution" in argv
    # other experiments keep the scale's sizes; asked sizes win over the experiment's
    assert experiment_scale("reset", "cpu") == SCALES["cpu"]
    asked = experiment_scale("survival", "cpu", total_frames=30_000_000, eval_every=None)
    assert asked.total_frames == 30_000_000 and asked.eval_every == 1_000_000
    assert experiment_scale("survival", "paper").total_frames == 1_000_000_000

    from scalar.experiments import runner as runner_mod

    def run_nothing(cells, *args, **kwargs):
        raise ExperimentError("stopped before its first run")

    monkeypatch.setattr(runner_mod, "run_local", run_nothing)
    cli = CliRunner()
    args = ["experiment", "survival", "--scale", "cpu", "--seeds", "1", "--out", str(tmp_path)]
    result = cli.invoke(app, [*args, "--total-frames", "30000000"])
    assert result.exit_code == 2 and "stopped before its first run" in result.output
    spec = json.loads((tmp_path / "experiment.json").read_text())
    assert spec["total_frames"] == 30_000_000 and spec["frames_per_skill"] == 2_000_000
    assert all("--total-frames 30000000" in shlex.join(c["argv"]) for c in spec["cells"])
    result = cli.invoke(app, args)
    assert result.exit_code == 2 and "total_frames=30000000, not 20000000" in result.output
