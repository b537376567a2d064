"""Ephemeral substitution in training (issue 13, item 1; paper Appendix D.2)."""

from __future__ import annotations

import pytest
from scalar_tasks import place_table_run

from scalar.algos.scalar.curriculum import train_scalar
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.experiments.rundir import RunDir


@pytest.mark.parametrize("merge", [True, False])
def test_a_pickaxe_run_trains_the_plan_substitution_gives(tmp_path, merge):
    """On: Collect Wood(3) -> Make Wood Pickaxe, whose expert places its own table; no
    Place Table skill is trained. Off: Place Table is a step (and a skill) of its own."""
    cfg = place_table_run(
        1, goal="make_wood_pickaxe", graduate_at=1.0, ephemeral_substitution=merge
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    library = train_scalar(cfg, run)
    if merge:
        assert [r.skill for r in library.records] == ["Collect Wood", "Make Wood Pickaxe"]
        assert library.records[-1].plan == [("Collect Wood", 3), ("Make Wood Pickaxe", 1)]
    else:
        assert [r.skill for r in library.records] == [
            "Collect Wood",
            "Place Table",
            "Make Wood Pickaxe",
        ]
    assert run.status["compilations"] == 1
    assert TrainRunConfig.from_dict(run.config).ephemeral_substitution is merge


def test_a_config_from_before_substitution_resumes_without_it():
    cfg = place_table_run(1).to_dict()
    assert cfg["ephemeral_substitution"] is True  # the default, as in the paper
    del cfg["ephemeral_substitution"]
    assert TrainRunConfig.from_dict(cfg).ephemeral_substitution is False
