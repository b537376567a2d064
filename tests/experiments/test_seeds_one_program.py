"""Seeds of a baseline in one program (vmap) train as each would alone."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from scalar.envs.craftax import EnvConfig
from scalar.experiments.baseline import BaselineRunConfig, train_baseline_seeds
from scalar.experiments.rundir import RunDir
from scalar.rl.checkpoint import read_item


def _config(algo: str, seed: int) -> BaselineRunConfig:
    from scalar.algos import get_algorithm

    algorithm = get_algorithm(algo)
    config = algorithm.preset("smoke")
    frames = config.num_envs * config.num_steps * 3
    return BaselineRunConfig(algo, EnvConfig(), config, frames, seed, checkpoint_every=2)


@pytest.mark.parametrize("algo", ["ppo-fc", "pqn"])
def test_vmapped_seeds_match_sequential_seeds(algo, tmp_path):
    together = [
        (_config(algo, s), RunDir.create(tmp_path / f"v{s}", _config(algo, s).to_dict()))
        for s in (0, 1)
    ]
    train_baseline_seeds(together)
    for s in (0, 1):
        alone = RunDir.create(tmp_path / f"s{s}", _config(algo, s).to_dict())
        train_baseline_seeds([(_config(algo, s), alone)])
        a = read_item(alone.latest_checkpoint(), "state")["params"]
        b = read_item(together[s][1].latest_checkpoint(), "state")["params"]
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=2e-4, atol=2e-5)
        for run in (alone, together[s][1]):
            status = run.status
            assert status["state"] == "finished" and status["compilations"] == 1
        metrics = [r["frames"] for r in together[s][1].read_metrics()]
        assert metrics == [r["frames"] for r in alone.read_metrics()]
    # the two seeds differ from each other
    p0 = read_item(together[0][1].latest_checkpoint(), "state")["params"]
    p1 = read_item(together[1][1].latest_checkpoint(), "state")["params"]
    assert any(not np.allclose(x, y) for x, y in zip(jax.tree.leaves(p0), jax.tree.leaves(p1)))


def test_seeds_in_one_program_share_their_config():
    with pytest.raises(ValueError, match="share everything but the seed"):
        a, b = _config("ppo-fc", 0), _config("ppo-fc", 1)
        b = BaselineRunConfig(b.algo, b.env, b.config, b.frames * 2, b.seed)
        train_baseline_seeds([(a, None), (b, None)])
