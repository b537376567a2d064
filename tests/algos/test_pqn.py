"""PQN and PQN-RNN: Q(lambda) targets against a Python loop, BatchRenorm, and probes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.algos.pqn import PQNLearner, QNetwork
from scalar.algos.pqn_rnn import PQNRNNLearner, recurrent_greedy_policy
from scalar.rl.batch_renorm import BatchRenorm
from scalar.rl.q_learning import QConfig, epsilon, epsilon_greedy, q_lambda_targets


def python_q_lambda(rewards, dones, next_max_q, gamma, lam):
    """G_t = r_t + gamma (1 - d_t) [(1 - lam) maxQ(s_{t+1}) + lam G_{t+1}], written as a loop."""
    T = len(rewards)
    out = np.zeros_like(rewards)
    for n in range(rewards.shape[1]):
        g = next_max_q[T - 1, n]
        for t in reversed(range(T)):
            boot = next_max_q[t, n] if t == T - 1 else (1 - lam) * next_max_q[t, n] + lam * g
            g = rewards[t, n] + (0.0 if dones[t, n] else gamma * boot)
            out[t, n] = g
    return out


@pytest.mark.parametrize("lam", [0.0, 0.5, 1.0])
def test_q_lambda_targets_match_a_python_loop(lam):
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(9, 5)).astype(np.float32)
    dones = rng.random((9, 5)) < 0.25
    next_max_q = rng.normal(size=(9, 5)).astype(np.float32)
    got = q_lambda_targets(jnp.array(rewards), jnp.array(dones), jnp.array(next_max_q), 0.9, lam)
    want = python_q_lambda(rewards, dones, next_max_q, 0.9, lam)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)
    if lam == 0.0:  # one-step targets
        one_step = rewards + 0.9 * (1 - dones) * next_max_q
        np.testing.assert_allclose(np.asarray(got), one_step, rtol=1e-5, atol=1e-5)


def test_epsilon_decays_linearly_then_holds():
    cfg = QConfig(eps_start=1.0, eps_finish=0.1, eps_decay=0.5)
    values = [float(epsilon(cfg, jnp.int32(u), 100)) for u in (0, 25, 50, 99)]
    np.testing.assert_allclose(values, [1.0, 0.55, 0.1, 0.1], atol=1e-6)
    # the horizon is the state's (traced) number of updates, not a constant of the program
    traced = jax.jit(lambda h: epsilon(cfg, jnp.int32(25), h))(jnp.float32(100))
    np.testing.assert_allclose(float(traced), 0.55, atol=1e-6)
    q = jnp.tile(jnp.array([[0.0, 1.0, 0.0]]), (4000, 1))
    greedy = epsilon_greedy(jax.random.PRNGKey(0), q, jnp.float32(0.0))
    assert bool((greedy == 1).all())
    mixed = epsilon_greedy(jax.random.PRNGKey(0), q, jnp.float32(0.3))
    assert abs(float((mixed != 1).mean()) - 0.3 * 2 / 3) < 0.03


def test_batch_renorm_normalises_in_training_and_uses_running_moments_after():
    layer = BatchRenorm(warmup_steps=5, momentum=0.9)
    x = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(0), (512, 4))
    variables = layer.init(jax.random.PRNGKey(1), x)
    y, updates = layer.apply(variables, x, mutable=["batch_stats"])
    np.testing.assert_allclose(np.asarray(y.mean(0)), 0.0, atol=1e-4)
    np.testing.assert_allclose(np.asarray(y.std(0)), 1.0, atol=1e-2)
    stats = updates["batch_stats"]
    for _ in range(60):  # the running moments settle on the data's
        _, updates = layer.apply(
            {**variables, **{"batch_stats": stats}}, x, mutable=["batch_stats"]
        )
        stats = updates["batch_stats"]
    assert int(stats["steps"]) == 61
    np.testing.assert_allclose(np.asarray(stats["mean"]), np.asarray(x.mean(0)), atol=0.05)
    evaluator = BatchRenorm(use_running_average=True)
    y_eval = evaluator.apply({**variables, "batch_stats": stats}, x)
    np.testing.assert_allclose(np.asarray(y_eval.mean(0)), 0.0, atol=0.05)
    # after warmup a shifted batch is corrected towards the running moments, not re-centred
    shifted, _ = layer.apply({**variables, "batch_stats": stats}, x + 1.0, mutable=["batch_stats"])
    assert float(shifted.mean()) > 0.3


def _bandit_config(**overrides):
    base = dict(num_envs=64, num_steps=2, hidden=32, depth=2, lr=3e-3, anneal_lr=False)
    return QConfig(**{**base, **overrides})


@pytest.mark.parametrize("norm", ["batch_renorm", "layer_norm"])
def test_pqn_solves_a_contextual_bandit(context_bandit, norm):
    cfg = _bandit_config(norm=norm, eps_start=0.5, eps_finish=0.0, eps_decay=0.5)
    # BatchRenorm's running moments (momentum 0.999, 1000 warm-up steps) act and
    # evaluate, so they must settle before the greedy policy can be read off them
    learner = PQNLearner(None, cfg, total_frames=64 * 2 * 1500, vec=context_bandit(64))
    state = learner.init(jax.random.PRNGKey(0))
    for _ in range(1500):
        state, m = learner.update(state)
    assert learner.trace_count == 1
    obs = jnp.eye(4)
    q = QNetwork.from_config(learner.network_config).apply(state.params, obs)
    assert (np.asarray(q.argmax(-1)) == np.arange(4)).all()
    chosen = np.asarray(q)[np.arange(4), np.arange(4)]
    np.testing.assert_allclose(chosen, 1.0, atol=0.25)  # one-step episodes: Q(c, c) = 1


def test_pqn_lambda_targets_learn_the_value_of_a_constant_reward(constant_reward):
    cfg = QConfig(
        num_envs=16,
        num_steps=16,
        num_minibatches=2,
        hidden=32,
        depth=2,
        lr=3e-3,
        gamma=0.9,
        q_lambda=0.8,
        anneal_lr=False,
        norm="layer_norm",
        norm_input=False,
    )
    learner = PQNLearner(None, cfg, total_frames=16 * 16 * 300, vec=constant_reward(16))
    state = learner.init(jax.random.PRNGKey(1))
    for _ in range(300):
        state, _ = learner.update(state)
    q = learner.network.apply(state.params, jnp.ones((1, 1)))
    np.testing.assert_allclose(np.asarray(q.max()), 10.0, atol=0.5)


def test_pqn_rnn_recalls_a_cue_and_its_policy_carries_the_memory(delayed_recall, recall):
    cfg = QConfig(
        num_envs=64,
        num_steps=20,
        update_epochs=2,
        num_minibatches=4,
        hidden=32,
        depth=1,
        lr=3e-3,
        q_lambda=0.5,
        eps_start=0.5,
        eps_finish=0.0,
        eps_decay=0.5,
        anneal_lr=False,
        norm="layer_norm",
    )
    learner = PQNRNNLearner(None, cfg, total_frames=64 * 20 * 200, vec=delayed_recall(64))
    state = learner.init(jax.random.PRNGKey(0))
    for _ in range(200):
        state, _ = learner.update(state)
    assert learner.trace_count == 1
    policy = recurrent_greedy_policy(learner.network_config, state.params)
    total = recall(policy)
    assert total > 0.9, total  # a memoryless policy gets 0.5
