"""PPO learns probe environments whose answers are known."""

import jax
import numpy as np

from scalar.algos.ppo_fc import PPOFCLearner
from scalar.rl.config import PPOConfig


def test_ppo_solves_a_contextual_bandit(context_bandit):
    cfg = PPOConfig(
        num_envs=64,
        num_steps=8,
        num_minibatches=4,
        hidden=32,
        lr=3e-3,
        ent_coef=0.0,
        anneal_lr=False,
    )
    learner = PPOFCLearner(None, cfg, total_frames=64 * 8 * 60, vec=context_bandit(64))
    state = learner.init(jax.random.PRNGKey(0))
    first = None
    for _ in range(60):
        state, m = learner.update(state)
        first = float(m["reward_mean"]) if first is None else first
    assert first < 0.45  # about 1/4 at the start
    assert float(m["reward_mean"]) > 0.9
    assert learner.trace_count == 1


def test_value_approaches_discounted_sum_of_constant_reward(constant_reward):
    cfg = PPOConfig(
        num_envs=16,
        num_steps=16,
        num_minibatches=2,
        hidden=32,
        lr=1e-3,
        gamma=0.9,
        gae_lambda=0.95,
        anneal_lr=False,
    )
    learner = PPOFCLearner(None, cfg, total_frames=16 * 16 * 300, vec=constant_reward(16))
    state = learner.init(jax.random.PRNGKey(1))
    for _ in range(300):
        state, m = learner.update(state)
    _, value = learner.network.apply(state.params, np.ones((1, 1), np.float32))
    assert abs(float(value[0]) - 10.0) < 1.0
