"""A point of health regained pays back what losing it cost (Craftax's own reward, and
the authors' ``health_penalty``); runs made before it keep training on losses only."""

from __future__ import annotations

import json

import pytest
from scalar_tasks import place_table_run
from typer.testing import CliRunner

import scalar.algos.scalar.curriculum as curriculum
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.cli.main import app
from scalar.experiments.rundir import RunDir


class Compiled(Exception):
    pass


@pytest.mark.parametrize("regain", [True, False])
def test_the_run_compiles_its_skill_table_as_its_config_says(tmp_path, monkeypatch, regain):
    seen = []

    def compiled(*args, **kwargs):
        seen.append(kwargs.get("health_regain"))
        raise Compiled

    monkeypatch.setattr(curriculum, "compile_skills", compiled)
    cfg = place_table_run(1, health_regain=regain)
    with pytest.raises(Compiled):
        curriculum.train_scalar(cfg, RunDir.create(tmp_path / "run", cfg.to_dict()))
    assert seen == [regain]


def test_the_flag_is_recorded_and_an_older_config_resumes_on_losses_only(tmp_path):
    cfg = place_table_run(1).to_dict()
    assert cfg["health_regain"] is True
    assert TrainRunConfig.from_dict(cfg).health_regain is True
    with pytest.raises(ValueError, match="config.json: health_regain must be true or false"):
        TrainRunConfig.from_dict(cfg | {"health_regain": "no"})
    del cfg["health_regain"]
    assert TrainRunConfig.from_dict(cfg).health_regain is False
    runner = CliRunner()
    import scalar.cli.main as main_mod

    runs = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(main_mod, "_run_curriculum", lambda cfg, run: runs.append(cfg))
        for flag in ([], ["--no-health-regain"]):
            out = tmp_path / f"out{len(runs)}"
            args = ["train", "--goal", "place_table", "--preset", "smoke", "--out", str(out)]
            result = runner.invoke(app, [*args, *flag])
            assert result.exit_code == 0, result.output
            assert json.loads((out / "config.json").read_text())["health_regain"] is (not flag)
    assert [c.health_regain for c in runs] == [True, False]
