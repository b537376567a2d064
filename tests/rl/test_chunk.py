"""Several updates per jitted call compute what as many single calls do, and the host
loop keeps its records, checkpoints and curve points where the user asked for them."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.algos import get_algorithm
from scalar.algos.ppo_fc import PPOFCLearner
from scalar.envs.craftax import EnvConfig
from scalar.experiments.baseline import BaselineRunConfig, train_baseline
from scalar.experiments.rundir import RunDir
from scalar.rl.chunk import auto_updates_per_call, scan_updates
from scalar.rl.config import PPOConfig


def _learner(context_bandit):
    cfg = PPOConfig(num_envs=16, num_steps=4, num_minibatches=2, hidden=8, lr=3e-3)
    return PPOFCLearner(None, cfg, total_frames=16 * 4 * 10, vec=context_bandit(16))


def test_a_scan_of_updates_equals_as_many_calls_and_skips_past_its_count(context_bandit):
    learner = _learner(context_bandit)
    one = learner.init(jax.random.PRNGKey(3))
    singles = []
    for _ in range(3):
        one, m = learner.update(one)
        singles.append(jax.device_get(m))
    assert learner.trace_count == 1

    many = learner.updates(4)
    state, stacked = many(learner.init(jax.random.PRNGKey(3)), jnp.int32(3))
    assert learner.trace_count == 2  # one more compilation, not one per shape query
    stacked = jax.device_get(stacked)
    assert int(state.update_step) == 3  # the fourth slot did not run
    for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(one.params)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    for j, m in enumerate(singles):
        for a, b in zip(
            jax.tree.leaves(jax.tree.map(lambda x, j=j: x[j], stacked)), jax.tree.leaves(m)
        ):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert all(np.all(x[3] == 0) for x in jax.tree.leaves(stacked))

    # another count is the same program
    state, _ = many(state, jnp.int32(1))
    assert int(state.update_step) == 4 and learner.trace_count == 2


def test_updates_per_call_is_checked_and_auto_is_one_on_the_cpu():
    with pytest.raises(ValueError, match=">= 1"):
        scan_updates(lambda s: (s, {}), 0, lambda s: {})
    assert auto_updates_per_call(5) == 5
    assert auto_updates_per_call(0) == (1 if jax.default_backend() == "cpu" else 8)


def test_the_host_loop_keeps_records_checkpoints_and_curves_at_their_updates(tmp_path):
    algorithm = get_algorithm("ppo-fc")
    config = algorithm.preset("cpu", num_envs=8, hidden=16, num_steps=16, num_minibatches=2)
    per_update = 8 * 16
    cfg = BaselineRunConfig(
        "ppo-fc",
        EnvConfig("classic"),
        config,
        frames=7 * per_update,
        seed=2,
        checkpoint_every=2,
        eval_every=3 * per_update,  # due after updates 3 and 6 (and at the end)
        eval_episodes=4,
        updates_per_call=4,
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    records = []
    last = train_baseline(cfg, run, progress=records.append)
    assert [r["update"] for r in records] == list(range(1, 8))
    assert all(r["sps"] > 0 for r in records)
    # the reset reserve's running totals (a ring of 2 worlds at 8 envs) ride along
    generated = [r["worlds_generated"] for r in records]
    assert generated == sorted(generated) and generated[0] >= 2
    assert all(0 <= r["resets_shared"] <= sum(x["episodes"] for x in records) for r in records)
    assert last["update"] == 7
    status = run.status
    assert status["state"] == "finished" and status["compilations"] == 1
    assert status["updates_per_call"] == 4
    # checkpoints at updates 2, 4, 6 (the last two kept) and the final one
    assert [
        p.name for p in sorted(run.checkpoints_dir.iterdir()) if not p.name.startswith(".")
    ] == ["00000006", "00000007"]
    evals = [json.loads(line) for line in (run.path / "evals.jsonl").read_text().splitlines()]
    assert [e["frames"] for e in evals] == [3 * per_update, 6 * per_update, 7 * per_update]
