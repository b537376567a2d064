"""PQN-RNN (paper Appendix D): PQN with an LSTM, trained on whole rollout sequences.

The encoder is ``depth`` Dense layers of ``hidden`` units with LayerNorm and ReLU
(the raw observation batch-renormalised first); the previous action, one-hot, joins
its output before an LSTM of ``hidden`` units and a linear Q head. The LSTM state
resets where an episode starts. Each minibatch holds whole per-env sequences of the
rollout and starts from the state the rollout started with; the Q(lambda) targets
are recomputed from the network being trained (gradient stopped), and the rollout's
last step only supplies the bootstrap.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.ppo_fc import episode_of, make_vec
from scalar.algos.pqn import Encoder, QNetworkConfig, apply_train
from scalar.envs.vec import jitted_reset
from scalar.rl.algorithm import Algorithm, Policy
from scalar.rl.q_learning import QPAPER_RNN, QConfig, epsilon_greedy, q_lambda_targets, td_loss
from scalar.rl.q_skeleton import QRollout, QSkeleton
from scalar.rl.skeleton import Runner


class ResettingLSTM(nn.Module):
    """An LSTM scanned over time (axis 0) whose (c, h) is zeroed where ``first`` holds."""

    hidden: int

    @functools.partial(
        nn.scan, variable_broadcast="params", split_rngs={"params": False}, in_axes=0, out_axes=0
    )
    @nn.compact
    def __call__(self, carry, inputs):
        x, first = inputs
        carry = jax.tree.map(lambda c: jnp.where(first[:, None], jnp.zeros_like(c), c), carry)
        carry, y = nn.OptimizedLSTMCell(self.hidden, name="cell")(carry, x)
        return carry, y


class RecurrentQNetwork(nn.Module):
    """(carry, obs (T, B, D), first (T, B), last_action (T, B), train) -> (carry, Q (T, B, A))."""

    num_actions: int
    hidden: int = 512
    depth: int = 1
    norm: str = "layer_norm"
    norm_input: bool = True

    @nn.compact
    def __call__(self, carry, obs, first, last_action, train: bool = False):
        x = Encoder(self.hidden, self.depth, self.norm, self.norm_input, name="encoder")(obs, train)
        x = jnp.concatenate([x, jax.nn.one_hot(last_action, self.num_actions)], axis=-1)
        carry, y = ResettingLSTM(self.hidden, name="lstm")(carry, (x, first))
        return carry, nn.Dense(self.num_actions, name="q")(y)

    @classmethod
    def from_config(cls, cfg: QNetworkConfig) -> RecurrentQNetwork:
        return cls(cfg.num_actions, cfg.hidden, cfg.depth, cfg.norm, cfg.norm_input)


def zero_carry(num_envs: int, hidden: int):
    """The LSTM's (c, h) of fresh episodes."""
    return (jnp.zeros((num_envs, hidden)), jnp.zeros((num_envs, hidden)))


@struct.dataclass
class QMemory:
    """The agent's carry between env steps."""

    lstm: Any  # (c (N, H), h (N, H)) before any reset for the current observation
    first: jnp.ndarray  # (N,) bool: the current observation starts an episode
    last_action: jnp.ndarray  # (N,) int32: the previous action (kept across episodes)


@struct.dataclass
class QSequenceSteps:
    obs: jnp.ndarray  # (T, N, D)
    actions: jnp.ndarray  # (T, N)
    rewards: jnp.ndarray  # (T, N)
    dones: jnp.ndarray  # (T, N) bool
    first: jnp.ndarray  # (T, N) bool
    last_action: jnp.ndarray  # (T, N)


class PQNRNNLearner(QSkeleton):
    """PQN with an LSTM; minibatches are whole per-env sequences."""

    sequences = True

    def __init__(self, env, config: QConfig, total_frames: int, vec=None):
        if config.num_envs % config.num_minibatches:
            raise ValueError(
                f"num_envs ({config.num_envs}) must divide into {config.num_minibatches} "
                "minibatches of whole sequences"
            )
        if config.num_steps < 2:
            raise ValueError("PQN-RNN needs num_steps >= 2 (the last step only bootstraps)")
        self.vec = make_vec(env, config.num_envs, vec)
        self.network_config = QNetworkConfig.of(self.vec, config)
        self.network = RecurrentQNetwork.from_config(self.network_config)
        self._reset_envs = jitted_reset(self.vec)
        super().__init__(config, total_frames)

    def fresh_memory(self, num_envs: int) -> QMemory:
        return QMemory(
            zero_carry(num_envs, self.config.hidden),
            jnp.ones((num_envs,), bool),
            jnp.zeros((num_envs,), jnp.int32),
        )

    def init(self, key: jax.Array):
        net_key, env_key, key = jax.random.split(key, 3)
        variables = self.network.init(
            net_key,
            zero_carry(2, self.config.hidden),
            jnp.zeros((1, 2, self.vec.obs_dim)),
            jnp.zeros((1, 2), bool),
            jnp.zeros((1, 2), jnp.int32),
        )
        runner = Runner(self._reset_envs(env_key), self.fresh_memory(self.vec.num_envs))
        return self.new_state(dict(variables), runner, key)

    def collect(self, state, key, eps):
        start = state.runner.memory.lstm
        runner, rollout, stats = super().collect(state, key, eps)
        return runner, rollout.replace(extras=(rollout.extras, start)), stats

    def step(self, state, runner: Runner, key, eps):
        act_key, env_key = jax.random.split(key)
        obs, memory = runner.env_state.obs, runner.memory
        lstm, q = self.network.apply(
            state.params, memory.lstm, obs[None], memory.first[None], memory.last_action[None]
        )
        q_values = q[0]
        action = epsilon_greedy(act_key, q_values, eps)
        env_state, info = self.vec.step(env_key, runner.env_state, action)
        data = QRollout(
            obs, action, info.reward, info.done, q_values, (memory.first, memory.last_action)
        )
        memory = QMemory(lstm, info.done, action.astype(jnp.int32))
        return Runner(env_state, memory), data, episode_of(info)

    def batch(self, state, rollout: QRollout):
        (first, last_action), start = rollout.extras
        steps = QSequenceSteps(
            rollout.obs, rollout.actions, rollout.rewards, rollout.dones, first, last_action
        )
        return steps, start

    def loss(self, params, variables, minibatch):
        steps, start = minibatch
        cfg = self.config
        (_, q), batch_stats = apply_train(
            self.network, params, variables, start, steps.obs, steps.first, steps.last_action
        )
        next_max_q = jax.lax.stop_gradient(q[1:].max(-1))  # (T - 1, N)
        targets = q_lambda_targets(
            steps.rewards[:-1], steps.dones[:-1], next_max_q, cfg.gamma, cfg.q_lambda
        )
        loss = td_loss(q[:-1], steps.actions[:-1], targets)
        chosen = jnp.take_along_axis(q[:-1], steps.actions[:-1, :, None], axis=-1)[..., 0]
        return loss, ({"td": loss, "q_taken": chosen.mean()}, batch_stats)


def recurrent_greedy_policy(network_config: QNetworkConfig, variables) -> Policy:
    """A saved PQN-RNN's greedy policy; the carry is (LSTM state, last action) per env."""
    network = RecurrentQNetwork.from_config(network_config)

    def init(num_envs: int):
        return zero_carry(num_envs, network_config.hidden), jnp.zeros((num_envs,), jnp.int32)

    def act(key, obs, carry):
        lstm, last_action = carry
        first = jnp.zeros((1, obs.shape[0]), bool)  # evaluation episodes never restart
        lstm, q = network.apply(variables, lstm, obs[None], first, last_action[None])
        action = jnp.argmax(q[0], axis=-1).astype(jnp.int32)
        return action, (lstm, action)

    return Policy(init, act)


PQN_RNN_CPU = replace(QPAPER_RNN, num_envs=256, num_steps=64, hidden=256)
"""Sized for a 2-core laptop CPU: fewer envs, shorter sequences, narrower layers."""
PQN_RNN_SMOKE = replace(
    PQN_RNN_CPU, num_envs=8, num_steps=16, update_epochs=1, num_minibatches=2, hidden=16
)
"""The whole pipeline in a minute or two (``--preset smoke``); the tests' size."""

ALGORITHM = Algorithm(
    name="pqn-rnn",
    config_type=QConfig,
    presets={"paper": QPAPER_RNN, "cpu": PQN_RNN_CPU, "smoke": PQN_RNN_SMOKE},
    make_learner=PQNRNNLearner,
    network_type=QNetworkConfig,
    make_policy=recurrent_greedy_policy,
)
