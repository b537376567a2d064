"""Probe fixtures: tiny vectorised environments whose right answer is known (PPO behaviour probes)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest
from flax import struct

from scalar.envs.vec import StepInfo


@struct.dataclass
class ProbeState:
    obs: jnp.ndarray  # (N, obs_dim)
    context: jnp.ndarray  # (N,)
    episode_return: jnp.ndarray
    episode_length: jnp.ndarray


class ContextBandit:
    """Observe a one-hot context c; reward 1 for action c, else 0; one-step episodes."""

    def __init__(self, num_envs: int, arms: int = 4):
        self.num_envs, self.obs_dim, self.num_actions = num_envs, arms, arms

    def _state(self, key, ep_return, ep_length):
        c = jax.random.randint(key, (self.num_envs,), 0, self.num_actions)
        return ProbeState(jax.nn.one_hot(c, self.obs_dim), c, ep_return, ep_length)

    def reset(self, key):
        z = jnp.zeros(self.num_envs)
        return self._state(key, z, z.astype(jnp.int32))

    def step(self, key, state, actions):
        reward = (actions == state.context).astype(jnp.float32)
        done = jnp.ones(self.num_envs, bool)
        z = jnp.zeros((self.num_envs, 1))
        info = StepInfo(reward, done, z, z, reward, jnp.ones(self.num_envs, jnp.int32),
                        (reward > 0)[:, None])  # fmt: skip
        zero = jnp.zeros(self.num_envs)
        return self._state(key, zero, zero.astype(jnp.int32)), info


class ConstantReward:
    """Reward 1 every step and no episode end: the value should approach 1 / (1 - gamma)."""

    def __init__(self, num_envs: int):
        self.num_envs, self.obs_dim, self.num_actions = num_envs, 1, 2

    def reset(self, key):
        n = self.num_envs
        return ProbeState(jnp.ones((n, 1)), jnp.zeros(n, jnp.int32), jnp.zeros(n),
                          jnp.zeros(n, jnp.int32))  # fmt: skip

    def step(self, key, state, actions):
        n = self.num_envs
        z = jnp.zeros((n, 1))
        info = StepInfo(jnp.ones(n), jnp.zeros(n, bool), z, z, jnp.zeros(n),
                        jnp.zeros(n, jnp.int32), jnp.zeros((n, 1), bool))  # fmt: skip
        return state, info


@pytest.fixture
def context_bandit():
    return ContextBandit


@pytest.fixture
def constant_reward():
    return ConstantReward
