"""--total-frames: prerequisites take up to --frames-per-skill each, the goal what remains."""

from __future__ import annotations

import json

import pytest
from scalar_tasks import FRAMES_PER_UPDATE as PER_UPDATE
from scalar_tasks import place_table_run

from scalar.algos.scalar.curriculum import train_scalar
from scalar.experiments.rundir import RunDir
from scalar.experiments.sinks import JsonlSink


def _run(tmp_path, total: int | None):
    # every budget is spent once: no rate counts before 10**9 attempts, so nothing
    # stops early; each skill graduates at the end (0 is the mark), the goal at
    # graduate_at although it trains toward a goal_success it cannot reach
    cfg = place_table_run(
        4, total_frames=total, graduate_at=0.0, goal_success=1.01, min_attempts=10**9
    )
    run = RunDir.create(tmp_path / f"run-{total}", cfg.to_dict())
    library = train_scalar(cfg, run, [JsonlSink(run)])
    run.release()  # as the process that trained it would at its exit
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


def test_an_extended_run_trains_its_goal_on_with_a_fresh_budget(tmp_path, resets):
    """scalar resume --total-frames: the finished goal's expert trains on (not reset) over
    what the new total leaves, with its lr schedule restarting over that; the record
    counts both stretches; the curve and the frame count go on from where they were."""
    from scalar.algos.scalar.extend import extend_config, extension_refusal
    from scalar.algos.scalar.run_config import TrainRunConfig

    total, more = 7 * PER_UPDATE, 11 * PER_UPDATE
    library, _, first = _run(tmp_path, total)  # Collect Wood 4 updates, the goal 3
    run = RunDir.open(tmp_path / f"run-{total}")
    cfg = TrainRunConfig.from_dict(run.config)
    assert extension_refusal(run, cfg, more) is None
    extended = train_scalar(
        TrainRunConfig.from_dict(extend_config(run, more)), run, [JsonlSink(run)]
    )
    wood, goal = extended.records
    assert wood == library.records[0] and resets == []
    assert (goal.skill, goal.frames) == ("Place Table", 7 * PER_UPDATE)
    assert goal.wall_time_s > library.records[1].wall_time_s
    status, metrics = run.status, run.read_metrics()
    assert (status["state"], status["frames"], status["total_frames"]) == ("finished", more, more)
    assert status["compilations"] == 1
    assert [m["frames"] for m in metrics] == [k * PER_UPDATE for k in range(1, 12)]
    assert metrics[: len(first)] == first
    later = metrics[len(first) :]
    assert {m["skill"] for m in later} == {"Place Table"}
    assert {m["skill_budget"] for m in later} == {4 * PER_UPDATE}
    # the lr anneals over the new budget, from where a fresh schedule starts
    assert later[0]["lr"] == first[0]["lr"] > first[-1]["lr"]
    assert later[-1]["lr"] < later[0]["lr"]
    assert run.config["extensions"] == [{"from": total, "to": more, "at_frames": total}]
    # nothing left to extend at the same total; a lower one, or an unfinished run, refused
    assert train_scalar(TrainRunConfig.from_dict(run.config), run).records == extended.records
    assert "not above the" in extension_refusal(run, cfg, more - PER_UPDATE)
    done = TrainRunConfig.from_dict({**run.config, "goal_success": 0.0})
    assert "already reached goal_success" in extension_refusal(run, done, 15 * PER_UPDATE)
    run.set_status("interrupted", frames=more)
    assert "not finished" in extension_refusal(run, cfg, 15 * PER_UPDATE)


def test_resume_total_frames_raises_the_config_or_refuses_in_one_line(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import scalar.cli.main as main_mod

    total = 5 * PER_UPDATE
    _run(tmp_path, total)
    path = tmp_path / f"run-{total}"
    runner = CliRunner()
    seen = []
    monkeypatch.setattr(main_mod, "_run_curriculum", lambda cfg, run: seen.append(cfg))
    for frames, message in [
        (total - PER_UPDATE, "is not above the"),
        (total, "has finished its"),
        ("-5", "--total-frames must be >= 1"),
    ]:
        result = runner.invoke(main_mod.app, ["resume", str(path), "--total-frames", str(frames)])
        assert result.exit_code == 2 and message in result.output, result.output
    assert "extensions" not in json.loads((path / "config.json").read_text()) and not seen
    result = runner.invoke(main_mod.app, ["resume", str(path), "--total-frames", str(2 * total)])
    assert result.exit_code == 0, result.output
    assert [cfg.total_frames for cfg in seen] == [2 * total]
    assert json.loads((path / "config.json").read_text())["total_frames"] == 2 * total
    baseline = tmp_path / "baseline"
    baseline.mkdir()
    (baseline / "config.json").write_text(json.dumps({"algo": "ppo_fc"}))  # no env, no frames
    (baseline / "status.json").write_text(json.dumps({"state": "finished", "frames": 10}))
    result = runner.invoke(main_mod.app, ["resume", str(baseline), "--total-frames", "99"])
    assert result.exit_code == 2 and "cannot extend to 99 frames" in result.output
    assert "extensions" not in json.loads((baseline / "config.json").read_text())
