"""PPO-RNN: sequences, resets at episode starts, and a memory probe PPO-FC cannot solve."""

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos.ppo_fc import PPOFCLearner
from scalar.algos.ppo_rnn import PPORNNLearner, RecurrentActorCritic, recurrent_policy
from scalar.rl.config import PPOConfig
from scalar.rl.skeleton import minibatches


def _train(learner_type, env, updates):
    cfg = PPOConfig(
        num_envs=64,
        num_steps=20,
        num_minibatches=4,
        hidden=32,
        lr=2e-3,
        ent_coef=0.003,
        anneal_lr=False,
    )
    learner = learner_type(None, cfg, total_frames=64 * 20 * updates, vec=env(64))
    state = learner.init(jax.random.PRNGKey(0))
    returns = []
    for _ in range(updates):
        state, m = learner.update(state)
        returns.append(float(m["return_sum"]) / max(float(m["episodes"]), 1.0))
    return learner, state, float(np.mean(returns[-10:]))


def test_rnn_recalls_a_cue_that_ppo_fc_cannot(delayed_recall, recall):
    rnn, state, rnn_return = _train(PPORNNLearner, delayed_recall, 150)
    _, _, fc_return = _train(PPOFCLearner, delayed_recall, 150)
    assert rnn_return > 0.9, rnn_return
    assert fc_return < 0.65, fc_return  # without memory the cue is a coin flip
    assert rnn.trace_count == 1
    # the saved policy carries the memory through evaluation too
    policy = recurrent_policy(rnn.network_config, state.params)
    total = recall(policy)
    assert total > 0.9


def test_hidden_state_resets_where_an_episode_starts():
    net = RecurrentActorCritic(num_actions=3, hidden=8)
    obs = jax.random.normal(jax.random.PRNGKey(0), (6, 2, 4))
    first = jnp.zeros((6, 2), bool).at[3, 0].set(True)
    params = net.init(jax.random.PRNGKey(1), jnp.zeros((2, 8)), obs, first)
    carry = jax.random.normal(jax.random.PRNGKey(2), (2, 8))
    _, logits, _ = net.apply(params, carry, obs, first)
    # env 0 from step 3 equals a fresh run of its last three steps from a zero state
    _, fresh, _ = net.apply(params, jnp.zeros((1, 8)), obs[3:, :1], first[3:, :1])
    np.testing.assert_allclose(logits[3:, 0], fresh[:, 0], rtol=1e-5, atol=1e-6)
    # env 1 never resets, so its carried state matters
    _, zero_start, _ = net.apply(params, jnp.zeros((2, 8)), obs, first)
    assert not np.allclose(logits[:, 1], zero_start[:, 1])


def test_sequence_minibatches_keep_whole_env_sequences():
    steps = jnp.arange(5 * 8).reshape(5, 8)  # value = 8 * t + env
    starts = jnp.arange(8) * 100
    mb_steps, mb_starts = minibatches((steps, starts), jax.random.PRNGKey(0), 4, True)
    assert mb_steps.shape == (4, 5, 2) and mb_starts.shape == (4, 2)
    envs = np.asarray(mb_steps[:, 0, :]).reshape(-1)
    assert sorted(envs.tolist()) == list(range(8))  # every env exactly once
    for m in range(4):
        for j in range(2):
            env = int(mb_steps[m, 0, j])
            assert np.asarray(mb_steps[m, :, j]).tolist() == [8 * t + env for t in range(5)]
            assert int(mb_starts[m, j]) == 100 * env  # the start state travels with it
