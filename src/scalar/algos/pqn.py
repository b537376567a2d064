"""PQN (the paper's PQN-FC, Appendix D): parallel Q-learning with a normalised MLP.

A Q-network of ``depth`` Dense layers of ``hidden`` units, each followed by a
normalisation (BatchRenorm by default, as in the paper) and ReLU, with the raw
observation batch-renormalised first. Acting is epsilon-greedy with the running
moments; there is no replay buffer and no target network. At lambda = 0 the target
``r + gamma * (1 - d) * max_a Q(s', a)`` is computed in the loss from the network
being trained (gradient stopped), with obs and next obs in one training forward
pass; at lambda > 0 the Q(lambda) targets are fixed from the rollout's Q-values.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.ppo_fc import episode_of, make_vec
from scalar.envs.vec import jitted_reset
from scalar.rl.algorithm import Algorithm, Policy, stateless
from scalar.rl.batch_renorm import BatchRenorm
from scalar.rl.q_learning import QPAPER_FC, QConfig, epsilon_greedy, q_lambda_targets, td_loss
from scalar.rl.q_skeleton import QRollout, QSkeleton
from scalar.rl.skeleton import Runner, flatten_steps


@dataclass(frozen=True)
class QNetworkConfig:
    """Everything needed to rebuild a :class:`QNetwork` from a checkpoint."""

    obs_dim: int
    num_actions: int
    hidden: int = 1024
    depth: int = 4
    norm: str = "batch_renorm"
    norm_input: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def of(cls, vec, config) -> QNetworkConfig:
        """The network a QConfig describes on ``vec``'s observations and actions (PQN's
        and PQN-RNN's: the recurrent one reads depth, hidden and norm for its encoder)."""
        return cls(
            vec.obs_dim,
            vec.num_actions,
            config.hidden,
            config.depth,
            config.norm,
            config.norm_input,
        )


def normalise(norm: str, train: bool, name: str | None = None):
    """The hidden-layer normalisation named by ``norm`` (identity for ``none``)."""
    if norm == "batch_renorm":
        return BatchRenorm(use_running_average=not train, name=name)
    if norm == "layer_norm":
        return nn.LayerNorm(name=name)
    return lambda x: x


class Encoder(nn.Module):
    """(optional input BatchRenorm) -> depth x [Dense -> norm -> ReLU]."""

    hidden: int
    depth: int
    norm: str
    norm_input: bool

    @nn.compact
    def __call__(self, x: jnp.ndarray, train: bool) -> jnp.ndarray:
        if self.norm_input:
            x = BatchRenorm(use_running_average=not train, name="input_norm")(x)
        for i in range(self.depth):
            x = nn.Dense(self.hidden, name=f"dense_{i}")(x)
            x = nn.relu(normalise(self.norm, train, f"norm_{i}")(x))
        return x


class QNetwork(nn.Module):
    """(obs (..., D), train) -> Q-values (..., A)."""

    num_actions: int
    hidden: int = 1024
    depth: int = 4
    norm: str = "batch_renorm"
    norm_input: bool = True

    @nn.compact
    def __call__(self, obs: jnp.ndarray, train: bool = False) -> jnp.ndarray:
        x = Encoder(self.hidden, self.depth, self.norm, self.norm_input, name="encoder")(obs, train)
        return nn.Dense(self.num_actions, name="q")(x)

    @classmethod
    def from_config(cls, cfg: QNetworkConfig) -> QNetwork:
        return cls(cfg.num_actions, cfg.hidden, cfg.depth, cfg.norm, cfg.norm_input)


@struct.dataclass
class Samples:
    obs: jnp.ndarray  # (B, D)
    actions: jnp.ndarray  # (B,)
    rewards: jnp.ndarray  # (B,)
    dones: jnp.ndarray  # (B,) bool
    next_obs: jnp.ndarray  # (B, D) the observation after the step (a reset one if done)
    targets: jnp.ndarray  # (B,) Q(lambda) targets; unused at lambda = 0


def apply_train(network, params, variables, *inputs):
    """A training forward pass: (outputs, new batch_stats or None)."""
    full = {**variables, "params": params}
    if "batch_stats" not in variables:
        return network.apply(full, *inputs, True), None
    out, updates = network.apply(full, *inputs, True, mutable=["batch_stats"])
    return out, updates["batch_stats"]


class PQNLearner(QSkeleton):
    """PQN on a batched env (``vec`` for tests' probe environments)."""

    def __init__(self, env, config: QConfig, total_frames: int, vec=None):
        self.vec = make_vec(env, config.num_envs, vec)
        self.network_config = QNetworkConfig.of(self.vec, config)
        self.network = QNetwork.from_config(self.network_config)
        self._reset_envs = jitted_reset(self.vec)
        super().__init__(config, total_frames)

    def init(self, key: jax.Array):
        net_key, env_key, key = jax.random.split(key, 3)
        variables = self.network.init(net_key, jnp.zeros((2, self.vec.obs_dim)))
        return self.new_state(dict(variables), Runner(self._reset_envs(env_key)), key)

    def step(self, state, runner: Runner, key, eps):
        act_key, env_key = jax.random.split(key)
        obs = runner.env_state.obs
        q_values = self.network.apply(state.params, obs)
        action = epsilon_greedy(act_key, q_values, eps)
        env_state, info = self.vec.step(env_key, runner.env_state, action)
        data = QRollout(obs, action, info.reward, info.done, q_values, env_state.obs)
        return runner.replace(env_state=env_state), data, episode_of(info)

    def batch(self, state, rollout: QRollout):
        targets = jnp.zeros_like(rollout.rewards)
        if self.config.q_lambda > 0:
            last_q = self.network.apply(state.params, rollout.extras[-1]).max(-1)
            next_max_q = jnp.concatenate([rollout.q_values[1:].max(-1), last_q[None]], axis=0)
            targets = q_lambda_targets(
                rollout.rewards, rollout.dones, next_max_q, self.config.gamma, self.config.q_lambda
            )
        samples = Samples(
            rollout.obs, rollout.actions, rollout.rewards, rollout.dones, rollout.extras, targets
        )
        return flatten_steps(samples)

    def loss(self, params, variables, mb: Samples):
        cfg = self.config
        if cfg.q_lambda > 0:
            q, batch_stats = apply_train(self.network, params, variables, mb.obs)
            targets = mb.targets
        else:  # one pass over obs and next obs: the next obs' Q gives the target
            both = jnp.concatenate([mb.obs, mb.next_obs], axis=0)
            q_both, batch_stats = apply_train(self.network, params, variables, both)
            q, q_next = jnp.split(q_both, 2, axis=0)
            not_done = 1.0 - mb.dones.astype(jnp.float32)
            targets = mb.rewards + cfg.gamma * not_done * q_next.max(-1)
        loss = td_loss(q, mb.actions, targets)
        chosen = jnp.take_along_axis(q, mb.actions[:, None], axis=-1)[:, 0]
        return loss, ({"td": loss, "q_taken": chosen.mean()}, batch_stats)


def greedy_policy(network_config: QNetworkConfig, variables) -> Policy:
    """The greedy policy of a saved Q-network (running-average norms)."""
    network = QNetwork.from_config(network_config)

    def act(key, obs):
        return jnp.argmax(network.apply(variables, obs), axis=-1)

    return stateless(act)


PQN_CPU = QConfig(num_envs=256, hidden=256, lr=1e-4)
"""Sized for a 2-core laptop CPU: narrower layers and fewer envs, same algorithm."""
PQN_SMOKE = replace(
    PQN_CPU, num_envs=8, num_steps=16, update_epochs=1, num_minibatches=2, hidden=16
)
"""The whole pipeline in a minute or two (``--preset smoke``); the tests' size."""

ALGORITHM = Algorithm(
    name="pqn",
    config_type=QConfig,
    presets={"paper": QPAPER_FC, "cpu": PQN_CPU, "smoke": PQN_SMOKE},
    make_learner=PQNLearner,
    network_type=QNetworkConfig,
    make_policy=greedy_policy,
)
