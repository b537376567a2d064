"""One run over several devices: on 2 (forced host) CPU devices, an update gives the
same result as on 1, with the envs split and everything else replicated."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent(
    """
    import sys
    import jax, jax.numpy as jnp, numpy as np
    sys.path.insert(0, sys.argv[1])
    from conftest import ContextBandit
    from scalar.algos.ppo_fc import PPOFCLearner
    from scalar.rl.config import PPOConfig

    assert jax.device_count() == 2, jax.devices()
    config = PPOConfig(num_envs=8, num_steps=4, num_minibatches=2, update_epochs=2, hidden=16)
    copy = lambda tree: jax.tree.map(jnp.copy, tree)

    one = PPOFCLearner(None, config, 10_000, vec=ContextBandit(8))
    start = one.init(jax.random.PRNGKey(0))
    expected = copy(start)
    for _ in range(3):
        expected, _ = one.update(expected)

    two = PPOFCLearner(None, config, 10_000, vec=ContextBandit(8))
    state = two.place(copy(start))
    for _ in range(3):
        state, metrics = two.update(state)
    # the envs stay split, the parameters replicated
    runner = jax.tree.leaves(state.runner)[0]
    assert len(runner.sharding.device_set) == 2 and not runner.sharding.is_fully_replicated
    param = jax.tree.leaves(state.params)[0]
    assert len(param.sharding.device_set) == 2 and param.sharding.is_fully_replicated
    for a, b in zip(jax.tree.leaves(expected.params), jax.tree.leaves(state.params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    try:
        two.place(copy(start), devices=3)
    except ValueError as e:
        assert "has 2" in str(e)
    else:
        raise AssertionError("3 devices on a 2-device machine")
    print("same update on 1 and 2 devices")
    """
)


def test_two_devices_give_the_same_update_as_one(tmp_path):
    env = os.environ | {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    env["JAX_PLATFORMS"] = "cpu"
    tests = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tests)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "same update on 1 and 2 devices" in out.stdout


def test_leaves_without_an_env_axis_are_replicated():
    import jax
    import jax.numpy as jnp

    from scalar.rl.devices import env_mesh, layout

    mesh = env_mesh(1, 8)
    tree = {"runner": {"obs": jnp.zeros((8, 3)), "count": jnp.zeros(())}, "w": jnp.zeros((8,))}
    shardings = layout(tree, mesh, lambda t: t["runner"], lambda t, r: t | {"runner": r})
    assert shardings["runner"]["obs"].spec == jax.sharding.PartitionSpec("envs")
    assert shardings["runner"]["count"].spec == jax.sharding.PartitionSpec()
    assert shardings["w"].spec == jax.sharding.PartitionSpec()  # not in the env subtree
