"""A point of health regained pays back what losing it cost (Craftax's own reward, and
the authors' ``health_penalty``); runs made before it keep training on losses only."""

from __future__ import annotations

import pytest
from scalar_tasks import configs_of_train, place_table_run

import scalar.algos.scalar.curriculum as curriculum
from scalar.algos.scalar.run_config import TrainRunConfig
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
    made = configs_of_train(tmp_path, [], ["--no-health-regain"])
    assert [saved["health_regain"] for saved, _ in made] == [True, False]
    assert [c.health_regain for _, c in made] == [True, False]
