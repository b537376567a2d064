"""PPO-TRXL (paper Appendix D): PPO with a gated Transformer-XL backbone.

While acting, each env keeps the inputs every layer saw at its last ``memory_len``
steps (:class:`~scalar.rl.transformer_xl.TXLMemory`). Training cuts each env's
rollout into chunks of ``window_grad`` steps and recomputes each chunk with gradient,
its keys being the chunk's own steps plus the cached window before it (the
activations recorded while acting, without gradient), so every step attends to the
same window, within its own episode, as when it acted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.ppo_fc import episode_of, make_vec
from scalar.envs.vec import jitted_reset
from scalar.rl.algorithm import Algorithm, Policy
from scalar.rl.config import PPOConfig
from scalar.rl.encoder import layout_name_for
from scalar.rl.networks import MLP
from scalar.rl.ppo import Batch, ppo_loss
from scalar.rl.skeleton import LearnerState, PPOHyper, PPOSkeleton, Rollout, Runner, sample_action
from scalar.rl.transformer_xl import (
    TransformerXL,
    TransformerXLConfig,
    TXLMemory,
    advance,
    chunk_counts,
    empty_memory,
    recompute_chunks,
)
from scalar.rl.transformer_xl import refresh as refresh_memory


@dataclass(frozen=True)
class TRXLConfig(PPOConfig):
    """PPO's values plus the backbone's (paper Table 3, PPO-TRXL column, by default)."""

    embed: int = 256
    """Width of the observation projection and of every transformer layer."""
    num_heads: int = 8
    num_layers: int = 2
    memory_len: int = 128
    """Cached steps per layer."""
    window_grad: int = 64
    """Steps per training chunk (must divide num_steps)."""
    gating_bias: float = 2.0
    """Initial bias that holds each GRU gate near the identity."""

    def backbone(self, vec=None) -> TransformerXLConfig:
        """The transformer's sizes; over ``vec``'s observations, its embedding reads them
        through the structured layer where ``encoder`` says so."""
        layout = layout_name_for(vec) if vec is not None and self.encoder == "structured" else None
        return TransformerXLConfig(
            self.embed, self.num_heads, self.num_layers, self.memory_len, self.gating_bias, layout
        )


def check_trxl(config: TRXLConfig) -> None:
    if config.num_steps % config.window_grad:
        raise ValueError(
            f"window_grad ({config.window_grad}) must divide num_steps ({config.num_steps})"
        )
    if config.embed % config.num_heads:
        raise ValueError(f"embed ({config.embed}) must divide into {config.num_heads} heads")
    if config.num_envs % config.num_minibatches:
        raise ValueError(
            f"num_envs ({config.num_envs}) must divide into {config.num_minibatches} "
            "minibatches of whole sequences"
        )
    for name in ("memory_len", "num_layers", "window_grad"):
        if getattr(config, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(config, name)}")


@dataclass(frozen=True)
class TRXLNetworkConfig:
    """Everything needed to rebuild a :class:`TRXLActorCritic` from a checkpoint."""

    obs_dim: int
    num_actions: int
    backbone: dict
    hidden: int = 256
    depth: int = 2

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def backbone_config(self) -> TransformerXLConfig:
        return TransformerXLConfig(**self.backbone)


class TRXLActorCritic(nn.Module):
    """(obs (B, G, D), mem keys/values, count (B, G)) -> (logits, value (B, G), StepOutput)."""

    backbone: TransformerXLConfig
    num_actions: int
    hidden: int = 256
    depth: int = 2

    def setup(self):
        self.transformer = TransformerXL(self.backbone)
        self.actor = MLP(self.hidden, self.depth, self.num_actions, 0.01)
        self.critic = MLP(self.hidden, self.depth, 1, 1.0)

    def memory_kv(self, cache):
        return self.transformer.memory_kv(cache)

    def __call__(self, obs, mem_keys, mem_values, count):
        x, step = self.transformer(obs, mem_keys, mem_values, count)
        return self.actor(x), self.critic(x)[..., 0], step

    @classmethod
    def from_config(cls, cfg: TRXLNetworkConfig) -> TRXLActorCritic:
        return cls(cfg.backbone_config, cfg.num_actions, cfg.hidden, cfg.depth)


@struct.dataclass
class TRXLSteps:
    ppo: Batch  # leaves (T, N, ...)
    count: jnp.ndarray  # (T, N) int32 episode window at acting time
    inputs: jnp.ndarray  # (T, N, L, E) layer inputs recorded while acting


def act_step(network, params, memory: TXLMemory, obs):
    """One step for every env: (logits (N, A), value (N,), StepOutput of one step)."""
    logits, value, step = network.apply(
        params, obs[:, None], memory.keys, memory.values, memory.count[:, None]
    )
    return logits[:, 0], value[:, 0], step


def refresh(network, params, memory: TXLMemory) -> TXLMemory:
    """``memory`` with keys and values recomputed from its inputs under ``params``."""
    return refresh_memory(
        lambda cache: network.apply(params, cache, method=TRXLActorCritic.memory_kv), memory
    )


class PPOTRXLLearner(PPOSkeleton):
    """PPO with a Transformer-XL; minibatches are whole per-env sequences."""

    sequences = True

    def __init__(self, env, config: TRXLConfig, total_frames: int, vec=None):
        check_trxl(config)
        self.vec = make_vec(env, config.num_envs, vec)
        self.backbone = config.backbone(self.vec)
        self.network_config = TRXLNetworkConfig(
            self.vec.obs_dim,
            self.vec.num_actions,
            self.backbone.to_dict(),
            config.hidden,
            config.depth,
        )
        self.network = TRXLActorCritic.from_config(self.network_config)
        self._reset_envs = jitted_reset(self.vec)
        super().__init__(config, total_frames)

    def init(self, key: jax.Array) -> LearnerState:
        net_key, env_key, key = jax.random.split(key, 3)
        memory = empty_memory(1, self.backbone)
        obs = jnp.zeros((1, 1, self.vec.obs_dim))
        params = self.network.init(net_key, obs, memory.keys, memory.values, memory.count[:, None])
        return LearnerState(
            params=params,
            opt_state=self.tx.init(params),
            runner=Runner(
                self._reset_envs(env_key), empty_memory(self.vec.num_envs, self.backbone)
            ),
            hyper=PPOHyper.from_config(self.config),
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            horizon=self.horizon(),
        )

    # -- skeleton hooks ---------------------------------------------------------------
    def collect(self, state, key):
        memory = refresh(self.network, state.params, state.runner.memory)  # new params
        state = state.replace(runner=state.runner.replace(memory=memory))
        start = memory.cache
        runner, rollout, stats = super().collect(state, key)
        return runner, rollout.replace(extras=(rollout.extras, start)), stats

    def step(self, state, runner: Runner, key):
        act_key, env_key = jax.random.split(key)
        obs, memory = runner.env_state.obs, runner.memory
        logits, value, out = act_step(self.network, state.params, memory, obs)
        action, log_prob = sample_action(act_key, logits)
        env_state, info = self.vec.step(env_key, runner.env_state, action)
        extras = (memory.count, out.inputs[:, 0])
        data = Rollout(obs, action, log_prob, value, info.reward, info.done, extras)
        memory = advance(memory, out, info.done)
        return Runner(env_state, memory), data, episode_of(info)

    def bootstrap(self, state, runner: Runner):
        return act_step(self.network, state.params, runner.memory, runner.env_state.obs)[1]

    def batch(self, state, rollout: Rollout, adv, targets):
        (count, inputs), start = rollout.extras
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        return TRXLSteps(ppo, count, inputs), start

    def forward_chunks(self, params, steps: TRXLSteps, start):
        """Recompute a minibatch of sequences chunk by chunk: (logits (T, B, A), values (T, B))."""
        to_bt = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731  (T, B, ...) <-> (B, T, ...)

        def chunk(o, cache, n):
            keys, values = self.network.apply(params, cache, method=TRXLActorCritic.memory_kv)
            logits, value, _ = self.network.apply(params, o, keys, values, n)
            return logits, value

        g = self.config.window_grad
        counts = chunk_counts(to_bt(steps.count), g)  # (C, B, G)
        logits, values = recompute_chunks(
            chunk, start, to_bt(steps.inputs), to_bt(steps.ppo.obs), g, counts
        )
        return to_bt(logits), to_bt(values)

    def loss(self, state, params, minibatch):
        steps, start = minibatch
        h = state.hyper
        logits, values = self.forward_chunks(params, steps, start)
        return ppo_loss(logits, values, steps.ppo, h.clip_eps, h.vf_coef, h.ent_coef)

    def metrics(self, state, rollout: Rollout, stats) -> dict:
        return super().metrics(state, rollout.replace(extras=()), stats)


def trxl_policy(network_config: TRXLNetworkConfig, params) -> Policy:
    """A saved PPO-TRXL policy; the carry is each env's transformer memory."""
    network = TRXLActorCritic.from_config(network_config)
    backbone = network_config.backbone_config

    def init(num_envs: int):
        return empty_memory(num_envs, backbone)

    def act(key, obs, memory):
        logits, _, out = act_step(network, params, memory, obs)
        never_done = jnp.zeros((obs.shape[0],), bool)  # evaluation episodes never restart
        return jax.random.categorical(key, logits), advance(memory, out, never_done)

    return Policy(init, act)


TRXL_PAPER = TRXLConfig(num_steps=128, gamma=0.999, ent_coef=0.002, hidden=256, depth=2)
"""The paper's PPO-TRXL values (Table 3 and Appendix D)."""
TRXL_CPU = TRXLConfig(
    num_envs=256,
    num_steps=64,
    num_minibatches=4,
    lr=3e-4,
    gamma=0.999,
    ent_coef=0.002,
    hidden=128,
    depth=2,
    embed=128,
    num_heads=4,
    memory_len=64,
    window_grad=32,
)
"""Sized for a 2-core laptop CPU: fewer envs, a narrower backbone and a shorter memory."""
TRXL_SMOKE = replace(
    TRXL_CPU,
    num_envs=8,
    num_steps=16,
    update_epochs=1,
    num_minibatches=2,
    hidden=16,
    embed=16,
    num_heads=2,
    memory_len=8,
    window_grad=8,
)
"""The whole pipeline in a minute or two (``--preset smoke``); the tests' size."""

ALGORITHM = Algorithm(
    name="ppo-trxl",
    config_type=TRXLConfig,
    presets={"paper": TRXL_PAPER, "cpu": TRXL_CPU, "smoke": TRXL_SMOKE},
    make_learner=PPOTRXLLearner,
    network_type=TRXLNetworkConfig,
    make_policy=trxl_policy,
)
