"""scalar train / resume / eval on real Craftax with tiny budgets."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from scalar.cli.main import app
from scalar.experiments.run_status import run_status

TRUE_KB = str(Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json")
TINY = ["--preset", "smoke", "--kb", TRUE_KB]
runner = CliRunner()


def _scalar(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "scalar.cli.main", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ.copy(),
        **kw,
    )


def _records(run: Path) -> list[dict]:
    file = run / "library" / "meta.json"
    return json.loads(file.read_text())["records"] if file.is_file() else []


TINY_TRXL = ["--backbone", "trxl"]  # the smoke preset's transformer


@pytest.mark.parametrize("backbone", [[], TINY_TRXL], ids=["fc", "trxl"])
def test_sigkill_mid_skill_then_resume_keeps_trained_skills(tmp_path, backbone):
    run = tmp_path / "run"
    args = [
        "train",
        "--goal",
        "make_wood_pickaxe",
        "--frames-per-skill",
        "2048",  # 16 updates of 8 envs x 16 steps: a kill lands inside the second skill
        "--no-analysis",
        "--graduate-at",
        "1.0",
        "--eval-every",
        "0",
        "--checkpoint-every",
        "4",
        "--out",
        str(run),
        *TINY,
        *backbone,
    ]
    proc = _scalar(*args)
    deadline = time.time() + 300
    progress = run / "progress" / "meta.json"

    def in_second_skill() -> bool:  # its mid-skill checkpoint is written
        # the checkpoint's own skill, not its text: the KB it carries names every skill,
        # so the first skill's checkpoint (still there while the library is saved) matched
        try:
            return (
                bool(_records(run))
                and json.loads(progress.read_text())["skill"] == "Make Wood Pickaxe"
            )
        except (OSError, ValueError, KeyError):
            return False

    while not in_second_skill() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.stdout.read()
    proc.send_signal(signal.SIGKILL)  # mid-way through the second (last) skill
    proc.wait()
    before = _records(run)
    assert [r["skill"] for r in before] == ["Collect Wood"]
    killed = json.loads((run / "status.json").read_text())
    # the compile count, the budgets and the checkpoint, for `scalar status`
    assert killed["state"] == "running" and killed["compilations"] == 1
    assert killed["frames_per_skill"] == 2048 and killed["skills_done"] == 1
    saved = json.loads(progress.read_text())
    # where `scalar status` says a resume starts is the checkpoint on disk
    where = run_status(run)["checkpoint_frames"]
    assert where == saved["attempt_start_frames"] + saved["frames"]
    resumed = _scalar("resume", str(run))
    output, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, output
    after = _records(run)
    # ephemeral substitution (the default): Make Wood Pickaxe places its own table
    assert [r["skill"] for r in after] == ["Collect Wood", "Make Wood Pickaxe"]
    assert after[0] == before[0]  # the skill trained before the kill is intact
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "finished" and status["skills_done"] == 2
    # the frames the killed attempt spent are counted, not lost: status counts all spent
    metrics = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert status["frames"] == metrics[-1]["frames"]
    # resumed from the mid-skill checkpoint: each update is logged once, none twice
    steps = {
        b - a for a, b in zip([0] + [r["frames"] for r in metrics], [r["frames"] for r in metrics])
    }
    assert steps == {128}  # the smoke preset's 8 envs x 16 steps
    assert not progress.exists()
    assert status["frames"] >= sum(r["frames"] for r in after)
    # a finished run cannot be resumed, and eval reads it
    result = runner.invoke(app, ["resume", str(run)])
    assert result.exit_code == 2 and "already finished" in result.output
    result = runner.invoke(app, ["eval", str(run), "--episodes", "4", "--max-steps", "60"])
    assert result.exit_code == 0, result.output
    report = json.loads((run / "eval.json").read_text())
    assert report["goal"] == "make_wood_pickaxe" and len(report["step_success"]) == 2
    assert report["policy"] == ("scalar-trxl" if backbone else "scalar")
    assert set(report["goal_success"]) == {"rate", "se"}


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--goal", "fly_to_moon"], "fly_to_moon"),
        (["train", "--goal", "place_table", "--kb", "/no/such.json"], "no such file"),
        (["train", "--goal", "place_table", "--reset-prob", "1.5"], "--reset-prob"),
        (["train", "--goal", "place_table", "--frames-per-skill", "0"], "--frames-per-skill"),
        (["train", "--goal", "place_table", "--shared-layers", "4"], "--shared-layers"),
        (["train", "--goal", "place_table", "--backbone", "rnn"], "--backbone"),
        (
            ["train", "--goal", "place_table", "--backbone", "trxl", "--shared-layers", "1"],
            "--shared-layers",
        ),
        (
            ["train", "--goal", "place_table", "--backbone", "trxl", "--set", "window_grad=7"],
            "window_grad",
        ),
        (["train", "--goal", "place_table", "--set", "nope=1"], "has no field"),
        (["train", "--goal", "place_table", "--env", "minecraft"], "unknown env"),
        (["resume", "/no/such/run"], "cannot resume"),
        (["train", "--goal", "place_table", "--llm", "gpt4"], "openai:MODEL"),
        (["train", "--goal", "place_table", "--llm", "openai:gpt-4o"], "OPENAI_API_KEY"),
        (["train", "--goal", "place_table", "--llm-budget-usd", "-1"], "--llm-budget-usd"),
        (["train", "--goal", "place_table", "--analysis-k", "0"], "--analysis-k"),
        (["train", "--goal", "place_table", "--max-skills", "4"], "more than --max-skills 4"),
    ],
)
def test_train_bad_input_is_one_line_exit_2(args, message, monkeypatch):
    for name in ("OPENAI_API_KEY", "OPENAI_BASE_URL", "ANTHROPIC_API_KEY"):
        monkeypatch.delenv(name, raising=False)
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert len([line for line in result.output.splitlines() if line.strip()]) == 1
