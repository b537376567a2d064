"""PPO-RNN (paper Appendix D): a ReLU embedding, a GRU, and two-layer ReLU actor and
critic heads. The hidden state resets where an episode starts; PPO trains on whole
per-env sequences of the 64-step rollout (truncated backpropagation through time),
re-running the GRU from the hidden state the rollout started with.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.ppo_fc import episode_of, make_vec
from scalar.envs.vec import jitted_reset
from scalar.rl.algorithm import Algorithm, Policy
from scalar.rl.config import PPO_CPU, PPO_PAPER, PPO_SMOKE, PPOConfig
from scalar.rl.encoder import ObsDense, ObsLayout, layout_name_for, layout_named
from scalar.rl.networks import ORTHOGONAL, SQRT2, dense
from scalar.rl.ppo import Batch, ppo_loss
from scalar.rl.skeleton import LearnerState, PPOHyper, PPOSkeleton, Rollout, Runner, sample_action


@dataclass(frozen=True)
class RecurrentConfig:
    """Everything needed to rebuild a :class:`RecurrentActorCritic` from a checkpoint."""

    obs_dim: int
    num_actions: int
    hidden: int = 512
    """Width of the embedding, the GRU and the head layers."""
    layout: str | None = None
    """Observation layout of the embedding layer (``scalar.rl.encoder``); None: dense."""

    def to_dict(self) -> dict:
        return asdict(self)


class ResettingGRU(nn.Module):
    """A GRU scanned over time (axis 0) whose state is zeroed where ``first`` holds."""

    hidden: int

    @functools.partial(
        nn.scan, variable_broadcast="params", split_rngs={"params": False}, in_axes=0, out_axes=0
    )
    @nn.compact
    def __call__(self, carry, inputs):
        x, first = inputs
        carry = jnp.where(first[:, None], jnp.zeros_like(carry), carry)
        carry, y = nn.GRUCell(self.hidden, name="cell")(carry, x)
        return carry, y


class RecurrentActorCritic(nn.Module):
    """(carry (B, H), obs (T, B, D), first (T, B)) -> (carry, logits (T, B, A), value (T, B))."""

    num_actions: int
    hidden: int = 512
    layout: ObsLayout | None = None

    @nn.compact
    def __call__(self, carry, obs, first):
        # the names flax gives nn.Dense layers in this order, so checkpoints read as before
        def layer(i, features, gain):
            return dense(features, gain, name=f"Dense_{i}")

        embed = ObsDense(self.hidden, self.layout, ORTHOGONAL(SQRT2), name="Dense_0")
        x = nn.relu(embed(obs))
        carry, h = ResettingGRU(self.hidden, name="gru")(carry, (x, first))
        a = nn.relu(layer(1, self.hidden, SQRT2)(h))
        a = nn.relu(layer(2, self.hidden, SQRT2)(a))
        c = nn.relu(layer(3, self.hidden, SQRT2)(h))
        c = nn.relu(layer(4, self.hidden, SQRT2)(c))
        logits = layer(5, self.num_actions, 0.01)(a)
        value = layer(6, 1, 1.0)(c)[..., 0]
        return carry, logits, value

    @classmethod
    def from_config(cls, cfg: RecurrentConfig) -> RecurrentActorCritic:
        return cls(cfg.num_actions, cfg.hidden, layout_named(cfg.layout))


@struct.dataclass
class Memory:
    """The agent's carry between env steps."""

    hidden: jnp.ndarray  # (N, H)
    first: jnp.ndarray  # (N,) bool: the current observation starts an episode


@struct.dataclass
class SequenceStart:
    hidden: jnp.ndarray  # (N, H) GRU state before the rollout's first step


@struct.dataclass
class SequenceSteps:
    ppo: Batch  # leaves (T, N, ...)
    first: jnp.ndarray  # (T, N) bool


class PPORNNLearner(PPOSkeleton):
    """PPO with a GRU; minibatches are whole per-env sequences."""

    sequences = True

    def __init__(self, env, config: PPOConfig, total_frames: int, vec=None):
        if config.num_envs % config.num_minibatches:
            raise ValueError(
                f"num_envs ({config.num_envs}) must divide into {config.num_minibatches} "
                "minibatches of whole sequences"
            )
        self.vec = make_vec(env, config.num_envs, vec)
        layout = layout_name_for(self.vec) if config.encoder == "structured" else None
        self.network_config = RecurrentConfig(
            self.vec.obs_dim, self.vec.num_actions, config.hidden, layout
        )
        self.network = RecurrentActorCritic.from_config(self.network_config)
        self._reset_envs = jitted_reset(self.vec)
        super().__init__(config, total_frames)

    def fresh_memory(self, num_envs: int) -> Memory:
        return Memory(jnp.zeros((num_envs, self.config.hidden)), jnp.ones((num_envs,), bool))

    def init(self, key: jax.Array) -> LearnerState:
        net_key, env_key, key = jax.random.split(key, 3)
        n = self.vec.num_envs
        obs = jnp.zeros((1, 1, self.vec.obs_dim))
        params = self.network.init(
            net_key, jnp.zeros((1, self.config.hidden)), obs, jnp.zeros((1, 1), bool)
        )
        return LearnerState(
            params=params,
            opt_state=self.tx.init(params),
            runner=Runner(self._reset_envs(env_key), self.fresh_memory(n)),
            hyper=PPOHyper.from_config(self.config),
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            horizon=self.horizon(),
        )

    def _act(self, params, memory: Memory, obs):
        hidden, logits, value = self.network.apply(
            params, memory.hidden, obs[None], memory.first[None]
        )
        return hidden, logits[0], value[0]

    # -- skeleton hooks ---------------------------------------------------------------
    def collect(self, state, key):
        start = SequenceStart(self.runner_of(state).memory.hidden)
        runner, rollout, stats = super().collect(state, key)
        return runner, rollout.replace(extras=(rollout.extras, start)), stats

    def step(self, state, runner: Runner, key):
        act_key, env_key = jax.random.split(key)
        obs, memory = runner.env_state.obs, runner.memory
        hidden, logits, value = self._act(state.params, memory, obs)
        action, log_prob = sample_action(act_key, logits)
        env_state, info = self.vec.step(env_key, runner.env_state, action)
        data = Rollout(obs, action, log_prob, value, info.reward, info.done, memory.first)
        return Runner(env_state, Memory(hidden, info.done)), data, episode_of(info)

    def bootstrap(self, state, runner: Runner):
        return self._act(state.params, runner.memory, runner.env_state.obs)[2]

    def batch(self, state, rollout: Rollout, adv, targets):
        first, start = rollout.extras
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        return SequenceSteps(ppo, first), start

    def loss(self, state, params, minibatch):
        steps, start = minibatch
        h = state.hyper
        _, logits, values = self.network.apply(params, start.hidden, steps.ppo.obs, steps.first)
        return ppo_loss(logits, values, steps.ppo, h.clip_eps, h.vf_coef, h.ent_coef)

    def metrics(self, state, rollout: Rollout, stats) -> dict:
        return super().metrics(state, rollout.replace(extras=()), stats)


def recurrent_policy(network_config: RecurrentConfig, params) -> Policy:
    """A saved PPO-RNN policy; the carry is the GRU state of each env's episode."""
    network = RecurrentActorCritic.from_config(network_config)

    def init(num_envs: int):
        return jnp.zeros((num_envs, network_config.hidden))

    def act(key, obs, hidden):
        first = jnp.zeros((1, obs.shape[0]), bool)  # evaluation episodes never restart
        hidden, logits, _ = network.apply(params, hidden, obs[None], first)
        return jax.random.categorical(key, logits[0]), hidden

    return Policy(init, act)


ALGORITHM = Algorithm(
    name="ppo-rnn",
    config_type=PPOConfig,
    presets={"paper": PPO_PAPER, "cpu": PPO_CPU, "smoke": PPO_SMOKE},
    make_learner=PPORNNLearner,
    network_type=RecurrentConfig,
    make_policy=recurrent_policy,
)
