"""``scalar status``: a run's standing from its files, live or not, never touching it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from typer.testing import CliRunner

from scalar.cli.main import app
from scalar.experiments.run_status import lock_holder, run_status
from scalar.experiments.rundir import RunDir

runner = CliRunner()

RECORD = {
    "skill": "Collect Wood",
    "skill_id": 0,
    "n": 2,
    "plan": [["Collect Wood", 2]],
    "frames": 600,
    "wall_time_s": 3.0,
    "success_rate": 0.5,
    "graduated": True,
    "target_frame_fraction": 1.0,
    "restarts": 1,
    "retrains": 0,
}


def scalar_run(tmp_path):
    run = tmp_path / "run"
    (run / "library").mkdir(parents=True)
    config = {"algo": "scalar", "env": {"name": "classic"}, "goal": "place_table"}
    (run / "config.json").write_text(json.dumps(config | {"total_frames": 4000}))
    status = {"state": "running", "frames": 600}
    (run / "status.json").write_text(json.dumps(status))
    (run / "library" / "meta.json").write_text(json.dumps({"records": [RECORD]}))
    # the mid-skill checkpoint, written against this library (one record)
    (run / "progress").mkdir()
    progress = {"records": 1, "attempt_start_frames": 600, "frames": 128}
    (run / "progress" / "meta.json").write_text(json.dumps(progress))
    update = {"skill": "Place Table", "skill_frames": 256, "skill_budget": 1024, "sps": 900.0}
    update |= {"frames": 856, "success_rate": 0.25, "target_frame_fraction": 0.4}
    lines = [json.dumps(update | {"frames": 728}), json.dumps(update)]
    # the last line is being written: passed over, the one before it counts
    (run / "metrics.jsonl").write_text("\n".join(lines) + '\n{"skill": "Pla')
    point = {"frames": 512, "goal_success": {"rate": 0.125, "se": 0.05}}
    point["step_success"] = {"1. Collect Wood(2)": {"rate": 0.75, "se": 0.1, "episodes": 8}}
    point["ends"] = {"death (energy)": 5, "success": 1, "running": 2}
    point["deaths"] = {"count": 5, "asleep": 0.2, "length_mean": 400.0}
    point["deaths"]["needs"] = {"food": 3.0, "drink": 2.0, "energy": 0.0}
    (run / "evals.jsonl").write_text(json.dumps(point) + "\n")
    return run


def test_a_killed_run_says_so_and_how_to_continue_it(tmp_path):
    run = scalar_run(tmp_path)
    result = runner.invoke(app, ["status", str(run)])
    assert result.exit_code == 0, result.output
    out = " ".join(result.output.split())
    assert "no process owns it (killed or crashed)" in out and f"scalar resume {run}" in out
    assert "frames: 856 of 4,000 (21.4%)" in out  # the latest update, past the last save
    assert "latest update: Place Table, 256/1,024 skill frames" in out
    assert "mid-skill checkpoint at 728 frames: a resume goes on from there" in out
    assert "Collect Wood(2)" in out and "frames outside these records: 256" in out
    assert "goal success 12.5% ± 5.0%" in out and "1. Collect Wood(2) 75%" in out
    assert "episodes ended: death (energy) 5, success 1, running 2" in out
    assert "at death (mean): food 3.0, drink 2.0, energy 0.0, asleep 20%, 400 steps" in out
    data = json.loads(runner.invoke(app, ["status", str(run), "--json"]).output)
    assert data["holder"] is None and data["skills"][0]["restarts"] == 1
    assert data["now"]["skill_frames"] == 256 and data["notes"] == []
    assert data["extensions"] == []


def test_an_extended_run_says_from_which_total(tmp_path):
    run = scalar_run(tmp_path)
    config = json.loads((run / "config.json").read_text())
    raises = [{"from": 2000, "to": 4000, "at_frames": 1990}, {"to": "x"}, 7]
    (run / "config.json").write_text(json.dumps(config | {"extensions": raises}))
    out = " ".join(runner.invoke(app, ["status", str(run)]).output.split())
    assert "frames: 856 of 4,000 (21.4%) (extended from 2,000 at 1,990)" in out
    assert run_status(run)["extensions"] == [raises[0]]


def test_a_checkpoint_of_an_older_library_is_not_where_a_resume_starts(tmp_path):
    run = scalar_run(tmp_path)
    stale = {"records": 0, "attempt_start_frames": 0, "frames": 128}
    (run / "progress" / "meta.json").write_text(json.dumps(stale))
    assert run_status(run)["checkpoint_frames"] is None
    (run / "progress" / "meta.json").write_text(json.dumps(stale | {"frames": True}))
    data = run_status(run)
    assert data["checkpoint_frames"] is None and "not an integer" in data["notes"][0]


def test_the_owner_is_named_across_processes_and_the_lock_is_never_taken(tmp_path):
    run = scalar_run(tmp_path)
    mine = RunDir(run).acquire()
    assert lock_holder(run) == os.getpid()
    assert "owned by pid" in " ".join(runner.invoke(app, ["status", str(run)]).output.split())
    mine.release()
    assert lock_holder(run) is None
    hold = (
        "import sys, time; from pathlib import Path; from scalar.experiments.rundir import RunDir;"
        "RunDir(Path(sys.argv[1])).acquire(); print('held', flush=True); time.sleep(60)"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", hold, str(run)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "held"
        deadline = time.monotonic() + 10
        while lock_holder(run) != child.pid and time.monotonic() < deadline:
            time.sleep(0.05)
        assert lock_holder(run) == child.pid
        assert run_status(run)["holder"] == child.pid
    finally:
        child.kill()
        child.wait()
    # status took nothing: this process owns the run at once
    RunDir(run).acquire().release()


def test_damaged_parts_are_named_and_left_out(tmp_path):
    run = scalar_run(tmp_path)
    (run / "library" / "meta.json").write_text("[1, 2")
    (run / "evals.jsonl").unlink()
    os.mkfifo(run / "evals.jsonl")  # reading it would block
    result = runner.invoke(app, ["status", str(run)])
    assert result.exit_code == 0, result.output
    assert "left out: library/meta.json: unreadable" in result.output
    assert "evals.jsonl: not a regular file" in result.output
    (run / "progress" / "meta.json").write_text('{"records": 1, "frames": "128"')
    result = runner.invoke(app, ["status", str(run)])
    assert "progress/meta.json: unreadable" in result.output and "checkpoint" not in result.output
    for bad in ("[]", "{bad", "\x00\xff"):
        (run / "status.json").write_text(bad)
        result = runner.invoke(app, ["status", str(run)])
        lines = [x for x in result.output.splitlines() if x.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and "status.json" in lines[0]
    result = runner.invoke(app, ["status", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "not a run directory" in result.output


def test_a_baseline_shows_its_score_and_leading_achievements(tmp_path):
    run = tmp_path / "ppo"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"algo": "ppo-fc", "env": {"name": "classic"}}))
    status = {"state": "finished", "frames": 2048, "compilations": 1, "wall_time_s": 60.0}
    (run / "status.json").write_text(json.dumps(status))
    (run / "metrics.jsonl").write_text(json.dumps({"update": 8, "frames": 2048, "sps": 5e3}))
    rates = {"collect_wood": {"rate": 0.9}, "place_table": {"rate": 0.4}}
    point = {"frames": 2048, "headline": 3.5, "achievements": rates}
    (run / "evals.jsonl").write_text(json.dumps(point))
    out = " ".join(runner.invoke(app, ["status", str(run)]).output.split())
    assert "ppo-fc on classic" in out and "state: finished" in out
    assert "compilations 1" in out and "latest update: 8, 5,000 SPS" in out
    assert "Crafter score 3.5%; collect_wood 90%, place_table 40%" in out


def test_an_experiment_lists_every_run_with_its_state_and_owner(tmp_path):
    exp = tmp_path / "exp"
    cells = [{"key": "reset-0"}, {"key": "reset-0.9"}, {"key": "../../elsewhere"}]
    (exp / "runs" / "reset-0").mkdir(parents=True)
    (exp / "experiment.json").write_text(json.dumps({"experiment": "reset", "cells": cells}))
    seeds = exp / "runs" / "reset-0"
    (seeds / "seeds.json").write_text(json.dumps({"kind": "seeds", "seeds": [0, 1], "config": {}}))
    for k, state in enumerate(("finished", "running")):
        run = seeds / f"seed-{k}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"algo": "scalar"}))
        (run / "status.json").write_text(json.dumps({"state": state, "frames": 1000 * (k + 1)}))
    owned = RunDir(seeds / "seed-1").acquire()
    try:
        data = json.loads(runner.invoke(app, ["status", str(exp), "--json"]).output)
        rows = {r["run"]: (r["state"], r["frames"], r["holder"]) for r in data["runs"]}
        assert rows == {
            "reset-0/seed-0": ("finished", 1000, None),
            "reset-0/seed-1": ("running", 2000, os.getpid()),
            "reset-0.9": ("absent", None, None),
        }  # a key that leaves the experiment is never read
    finally:
        owned.release()
    out = " ".join(runner.invoke(app, ["status", str(exp)]).output.split())
    assert "running, unowned (killed?)" in out and "1 absent, 1 finished, 1 running" in out
    seeds_out = runner.invoke(app, ["status", str(seeds), "--json"]).output
    assert [r["run"] for r in json.loads(seeds_out)["runs"]] == [
        "seed-0 (seed 0)",
        "seed-1 (seed 1)",
    ]
    (exp / "experiment.json").write_text('{"cells": 3}')
    result = runner.invoke(app, ["status", str(exp)])
    assert result.exit_code == 2 and "'cells' is not a list" in result.output
