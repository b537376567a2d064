"""PPO-TRXL: attention stays inside an episode, training recomputes what acting saw,
and the memory lets it solve a recall probe."""

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos.ppo_trxl import PPOTRXLLearner, TRXLConfig, trxl_policy
from scalar.rl.transformer_xl import (
    StepOutput,
    TransformerXL,
    TransformerXLConfig,
    advance,
    chunk_distances,
    empty_memory,
)

SMALL = TransformerXLConfig(embed=16, num_heads=2, num_layers=2, memory_len=6)


def _backbone():
    net = TransformerXL(SMALL)
    memory = empty_memory(3, SMALL)
    params = net.init(
        jax.random.PRNGKey(0), jnp.zeros((3, 1, 5)), memory.keys, memory.values, jnp.zeros((3, 1))
    )
    return net, params


def test_distances_count_steps_back_and_mark_the_future():
    d = chunk_distances(memory_len=3, chunk=2)
    # query 0 sits at key 3 (distance 0); query 1 at key 4
    np.testing.assert_array_equal(d, [[3, 2, 1, 0, -1], [4, 3, 2, 1, 0]])


def test_cached_steps_of_an_earlier_episode_do_not_change_the_output():
    net, params = _backbone()
    obs = jax.random.normal(jax.random.PRNGKey(1), (3, 1, 5))
    shape = (3, 6, 2, 2, 8)  # (N, M, L, H, d)
    keys = jax.random.normal(jax.random.PRNGKey(2), shape)
    values = jax.random.normal(jax.random.PRNGKey(3), shape)
    noise = jax.random.normal(jax.random.PRNGKey(4), (3, 4, 2, 2, 8))
    count = jnp.full((3, 1), 2)  # only the newest two cached steps are this episode's
    out_a, _ = net.apply(params, obs, keys, values, count)
    out_b, _ = net.apply(params, obs, keys.at[:, :4].set(noise), values.at[:, :4].set(noise), count)
    np.testing.assert_allclose(np.asarray(out_a), np.asarray(out_b), atol=1e-5)
    # ... while a step of the current episode does change it
    out_c, _ = net.apply(params, obs, keys, values.at[:, 5].add(1.0), count)
    assert float(jnp.abs(out_c - out_a).max()) > 1e-3
    # a fresh episode (count 0) sees only itself, whatever the memory holds
    zero = jnp.zeros((3, 1), jnp.int32)
    fresh_a, _ = net.apply(params, obs, keys, values, zero)
    fresh_b, _ = net.apply(params, obs, jnp.zeros(shape), jnp.zeros(shape), zero)
    np.testing.assert_allclose(np.asarray(fresh_a), np.asarray(fresh_b), atol=1e-5)


def test_memory_window_restarts_at_an_episode_end():
    memory = empty_memory(2, SMALL)
    step = StepOutput(jnp.ones((2, 1, 2, 16)), jnp.ones((2, 1, 2, 2, 8)), jnp.ones((2, 1, 2, 2, 8)))
    for _ in range(8):
        memory = advance(memory, step, jnp.array([False, False]))
    assert memory.count.tolist() == [6, 6]  # capped at memory_len
    memory = advance(memory, step, jnp.array([True, False]))
    assert memory.count.tolist() == [0, 6]


def _config(**kw):
    base = dict(
        num_envs=8,
        num_steps=12,
        num_minibatches=2,
        hidden=16,
        embed=16,
        num_heads=2,
        memory_len=5,
        window_grad=4,
        anneal_lr=False,
    )
    return TRXLConfig(**{**base, **kw})


def test_training_chunks_recompute_exactly_what_acting_computed(delayed_recall):
    """With the acting parameters, the chunked training pass over a rollout (episodes
    of 5 steps, so boundaries fall inside and across chunks) gives the rollout's own
    values and log-probabilities."""
    learner = PPOTRXLLearner(None, _config(), total_frames=8 * 12 * 4, vec=delayed_recall(8))
    state = learner.init(jax.random.PRNGKey(0))
    state, _ = learner.update(state)  # the memory now holds a previous rollout
    runner, rollout, _ = learner.collect(state, jax.random.PRNGKey(7))
    steps, start = learner.batch(state, rollout, rollout.values, rollout.values)
    logits, values = learner.forward_chunks(state.params, steps, start)
    np.testing.assert_allclose(np.asarray(values), np.asarray(rollout.values), atol=1e-4)
    log_p = jax.nn.log_softmax(logits)
    taken = jnp.take_along_axis(log_p, rollout.actions[..., None], axis=-1)[..., 0]
    np.testing.assert_allclose(np.asarray(taken), np.asarray(rollout.log_probs), atol=1e-4)
    assert bool(rollout.dones.any())


def test_trxl_recalls_a_cue_and_its_policy_carries_the_memory(delayed_recall, recall):
    cfg = _config(num_envs=64, num_steps=20, num_minibatches=4, lr=2e-3, ent_coef=0.003)
    cfg = TRXLConfig(**{**cfg.to_dict(), "window_grad": 10, "gamma": 0.99})
    learner = PPOTRXLLearner(None, cfg, total_frames=64 * 20 * 120, vec=delayed_recall(64))
    state = learner.init(jax.random.PRNGKey(0))
    for _ in range(120):
        state, m = learner.update(state)
    assert learner.trace_count == 1
    policy = trxl_policy(learner.network_config, state.params)
    total = recall(policy)
    assert total > 0.9, total  # a memoryless policy gets 0.5
