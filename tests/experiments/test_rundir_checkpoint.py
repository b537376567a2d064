"""Run directories and self-describing checkpoints."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir, RunDirError
from scalar.rl.checkpoint import CheckpointError, load_policy, save_policy
from scalar.rl.networks import NetworkConfig, build_network


def test_policy_rebuilds_from_its_directory_alone(tmp_path):
    net_cfg = NetworkConfig(kind="ppo_fc", obs_dim=5, num_actions=3, hidden=8, depth=2)
    net = build_network(net_cfg)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 5)))
    path = save_policy(tmp_path / "ck", params, net_cfg, EnvConfig("craftax"), {"frames": 7})
    assert not any(p.name.startswith(".tmp") for p in tmp_path.iterdir())
    cfg2, env2, params2, meta = load_policy(path)
    assert cfg2 == net_cfg and env2 == EnvConfig("craftax") and meta["frames"] == 7
    x = jnp.arange(10.0).reshape(2, 5)
    for a, b in zip(net.apply(params, x), build_network(cfg2).apply(params2, x)):
        np.testing.assert_allclose(a, b)


def test_unknown_format_and_incomplete_checkpoints_are_rejected(tmp_path):
    net_cfg = NetworkConfig(kind="ppo_fc", obs_dim=2, num_actions=2, hidden=4, depth=1)
    params = build_network(net_cfg).init(jax.random.PRNGKey(0), jnp.zeros((1, 2)))
    path = save_policy(tmp_path / "ck", params, net_cfg, EnvConfig())
    meta = json.loads((path / "meta.json").read_text())
    (path / "meta.json").write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format 99"):
        load_policy(path)
    (tmp_path / "half").mkdir()
    with pytest.raises(CheckpointError, match="not a complete checkpoint"):
        load_policy(tmp_path / "half")


def test_rundir_refuses_to_overwrite_and_unfinished_runs(tmp_path):
    run = RunDir.create(tmp_path / "r", {"a": 1})
    with pytest.raises(RunDirError, match="not empty"):
        RunDir.create(tmp_path / "r", {"a": 2})
    assert RunDir.open(tmp_path / "r").config == {"a": 1}  # nothing was lost
    with pytest.raises(RunDirError, match="not a finished run"):
        run.require_finished()
    run.set_status("finished")
    with pytest.raises(RunDirError, match="no checkpoint"):
        run.require_finished()
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.json").write_text("{not json")
    (tmp_path / "bad" / "status.json").write_text("{}")
    with pytest.raises(RunDirError, match="unreadable"):
        RunDir.open(tmp_path / "bad")
