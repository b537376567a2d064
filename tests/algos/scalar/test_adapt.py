"""scalar analyze: trajectory analysis after training revises the library's KB."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from scalar_tasks import place_table_run
from typer.testing import CliRunner

from scalar.algos.scalar.curriculum import train_scalar
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.library import load_library
from scalar.algos.scalar.review import TrajectoryAnalysis
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.analysis.trajectory import Change, Execution
from scalar.cli.main import app
from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPOConfig
from scalar.skills import parse_kb

TRUE_KB = str(Path(__file__).parents[2] / "data" / "kb" / "classic_true_recipes.json")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    cfg = place_table_run(2)
    run = RunDir.create(tmp_path_factory.mktemp("adapt") / "run", cfg.to_dict())
    train_scalar(cfg, run)
    run.release()  # hand the run over, as the CLI does when training ends
    return run


def table_used(wood: float) -> Execution:
    change = Change(4, "PLACE_TABLE", {"wood": -wood, "achievement:PLACE_TABLE": 1.0})
    return Execution(
        "Place Table",
        1,
        "success",
        {"wood": 3.0},
        {"wood": 3.0 - wood},
        (change,),
        {"PLACE_TABLE": 1},
        5,
    )


def test_a_changed_recipe_is_adopted_without_retraining(finished_run, monkeypatch):
    """As if the game now charged 3 wood for a table (the paper's recipe-change test)."""
    run = RunDir.open(finished_run.path)
    params_before = load_library(run.path / "library").params

    def recorded(self, state, steps, success, salt=0):
        assert [s.skill for s in steps] == ["Collect Wood", "Place Table"]
        return {0: [], 1: [table_used(3.0)] * 3}

    monkeypatch.setattr(TrajectoryAnalysis, "record", recorded)
    result = CliRunner().invoke(app, ["analyze", str(run.path)])
    assert result.exit_code == 0, result.output
    assert "consumption wood: lambda n: 2 -> lambda n: 3" in result.output
    library = load_library(run.path / "library")
    table = parse_kb(library.kb).skill("Place Table")
    assert str(table.requirements["wood"]) == str(table.consumption["wood"]) == "lambda n: 3"
    version = json.loads((run.path / "specs" / "place_table.v1.json").read_text())
    assert version["evidence"]["trained"] is True
    # the policy is kept as trained
    for a, b in zip(library.params["experts"][0]["w"], params_before["experts"][0]["w"]):
        assert (a == b).all()
    # scalar history gives the goal plan before and after (Collect Wood carries 3 now)
    result = CliRunner().invoke(app, ["history", str(run.path)])
    assert result.exit_code == 0, result.output
    assert "goal plan with the starting KB: Collect Wood(2) -> Place Table(1)" in result.output
    assert "goal plan as trained: Collect Wood(3) -> Place Table(1)" in result.output
    # a second look at the same executions changes nothing
    result = CliRunner().invoke(app, ["analyze", str(run.path)])
    assert result.exit_code == 0 and "unchanged" in result.output


def test_analyze_records_in_the_changed_game_that_recipes_name(finished_run, monkeypatch):
    """``--recipes`` swaps the game the executions are recorded in, not the run's config;
    ``scalar eval --recipes`` then plans and runs in that game too."""
    run = RunDir.open(finished_run.path)
    seen = []

    def recorded(self, state, steps, success, salt=0):
        seen.append(self.learner.chain.vec.env.config.recipes)
        return {0: [], 1: []}

    monkeypatch.setattr(TrajectoryAnalysis, "record", recorded)
    result = CliRunner().invoke(app, ["analyze", str(run.path), "--recipes", "table_3_wood"])
    assert result.exit_code == 0, result.output
    assert [r.name for r in seen] == ["table_3_wood"]
    assert run.config["env"]["recipes"] is None  # the run trained in the game as it was
    args = ["eval", str(run.path), "--episodes", "2", "--max-steps", "20"]
    out = finished_run.path / "eval_changed.json"
    result = CliRunner().invoke(app, [*args, "--recipes", "table_3_wood", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["recipes"]["name"] == "table_3_wood"
    result = CliRunner().invoke(app, ["analyze", str(run.path), "--recipes", "table_4_wood"])
    assert result.exit_code == 2 and "not a variant" in result.output


def test_analyze_refuses_what_it_cannot_read(tmp_path):
    result = CliRunner().invoke(app, ["analyze", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "error" in result.output
    cfg = replace(TrainRunConfig(EnvConfig("classic"), PPOConfig(), ScalarConfig(), "place_table"))
    run = RunDir.create(tmp_path / "fresh", cfg.to_dict())
    result = CliRunner().invoke(app, ["analyze", str(run.path)])
    assert result.exit_code == 2 and "no skill library" in result.output
