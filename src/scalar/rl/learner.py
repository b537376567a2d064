"""PPO-FC learner: one jitted ``update(state) -> (state, metrics)``.

Rollout, GAE and all epochs/minibatches happen inside the update. Logging,
checkpoints and evaluation live in the Python loop around it
(``scalar.experiments.baseline``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import VecEnv, VecEnvState
from scalar.rl.config import Derived, PPOConfig, derive
from scalar.rl.networks import NetworkConfig, build_network
from scalar.rl.ppo import Batch, compute_gae, ppo_loss
from scalar.rl.update import annealed_lr, make_optimizer, ppo_epochs


@struct.dataclass
class PPOHyper:
    """Hyperparameters that enter the update as traced values (sweepable)."""

    lr: jnp.ndarray
    gamma: jnp.ndarray
    gae_lambda: jnp.ndarray
    clip_eps: jnp.ndarray
    ent_coef: jnp.ndarray
    vf_coef: jnp.ndarray

    @classmethod
    def from_config(cls, c: PPOConfig) -> PPOHyper:
        f = jnp.float32
        return cls(f(c.lr), f(c.gamma), f(c.gae_lambda), f(c.clip_eps), f(c.ent_coef), f(c.vf_coef))


@struct.dataclass
class LearnerState:
    """Everything the update carries from one call to the next."""

    params: Any
    opt_state: Any
    env_state: VecEnvState
    hyper: PPOHyper
    key: jax.Array
    update_step: jnp.ndarray  # () int32


@struct.dataclass
class Rollout:
    """(T, N, ...) data collected by one rollout."""

    obs: jnp.ndarray
    actions: jnp.ndarray
    log_probs: jnp.ndarray
    values: jnp.ndarray
    rewards: jnp.ndarray
    dones: jnp.ndarray


def episode_stats(done, ep_return, ep_length, achievements) -> dict[str, jnp.ndarray]:
    """Sums over finished episodes of a (T, N) rollout; host turns them into rates."""
    d = done.astype(jnp.float32)
    return {
        "episodes": d.sum(),
        "return_sum": (d * ep_return).sum(),
        "length_sum": (d * ep_length).sum(),
        "achievement_counts": (d[..., None] * achievements).sum((0, 1)),
    }


def sample_action(key, logits):
    action = jax.random.categorical(key, logits)
    log_p = jax.nn.log_softmax(logits)
    return action, jnp.take_along_axis(log_p, action[:, None], axis=-1)[:, 0]


class PPOLearner:
    """PPO-FC on a batched env. ``trace_count`` counts compilations of ``update``.

    ``vec`` defaults to our Craftax VecEnv; any object with the same ``reset``/``step``
    contract, ``num_envs``, ``obs_dim`` and ``num_actions`` works (tests use tiny
    probe environments whose right answer is known).
    """

    def __init__(
        self,
        env: CraftaxEnv | None,
        config: PPOConfig,
        total_frames: int,
        vec: VecEnv | None = None,
    ):
        self.config = config
        self.derived: Derived = derive(config, total_frames)
        if vec is None:
            if env is None:
                raise ValueError("give an env or a vec env")
            vec = VecEnv(env, config.num_envs, config.reset_ratio)
        if vec.num_envs != config.num_envs:
            raise ValueError(f"vec env has {vec.num_envs} envs, config says {config.num_envs}")
        self.vec = vec
        self.network_config = NetworkConfig(
            kind="ppo_fc",
            obs_dim=vec.obs_dim,
            num_actions=vec.num_actions,
            hidden=config.hidden,
            depth=config.depth,
        )
        self.network = build_network(self.network_config)
        self.tx = make_optimizer(config.max_grad_norm)
        self.trace_count = 0
        self.update = jax.jit(self._update, donate_argnums=0)

    def init(self, key: jax.Array) -> LearnerState:
        net_key, env_key, key = jax.random.split(key, 3)
        params = self.network.init(net_key, jnp.zeros((1, self.vec.obs_dim)))
        return LearnerState(
            params=params,
            opt_state=self.tx.init(params),
            env_state=self.vec.reset(env_key),
            hyper=PPOHyper.from_config(self.config),
            key=key,
            update_step=jnp.zeros((), jnp.int32),
        )

    # -- the jitted update ------------------------------------------------------------
    def _rollout(self, params, env_state, key):
        def step(env_state, step_key):
            act_key, env_key = jax.random.split(step_key)
            logits, value = self.network.apply(params, env_state.obs)
            action, log_prob = sample_action(act_key, logits)
            next_state, info = self.vec.step(env_key, env_state, action)
            data = Rollout(env_state.obs, action, log_prob, value, info.reward, info.done)
            stats = (info.done, info.episode_return, info.episode_length, info.achievements)
            return next_state, (data, stats)

        keys = jax.random.split(key, self.config.num_steps)
        env_state, (rollout, stats) = jax.lax.scan(step, env_state, keys)
        return env_state, rollout, episode_stats(*stats)

    def _update(self, state: LearnerState):
        self.trace_count += 1  # runs only while tracing
        key, roll_key, epoch_key = jax.random.split(state.key, 3)
        env_state, rollout, stats = self._rollout(state.params, state.env_state, roll_key)
        _, last_value = self.network.apply(state.params, env_state.obs)
        h = state.hyper
        adv, targets = compute_gae(
            rollout.rewards, rollout.values, rollout.dones, last_value, h.gamma, h.gae_lambda
        )
        batch = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        batch = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
        lr = annealed_lr(h.lr, state.update_step, self.derived.num_updates, self.config.anneal_lr)

        def loss_fn(p, mb: Batch):
            logits, values = self.network.apply(p, mb.obs)
            return ppo_loss(logits, values, mb, h.clip_eps, h.vf_coef, h.ent_coef)

        cfg = self.config
        params, opt_state, loss = ppo_epochs(
            loss_fn, self.tx, state.params, state.opt_state, batch, lr, epoch_key,
            cfg.update_epochs, cfg.num_minibatches,
        )  # fmt: skip
        metrics = {
            **stats,
            "loss": loss._asdict(),
            "reward_mean": rollout.rewards.mean(),
            "value_mean": rollout.values.mean(),
            "lr": lr,
        }
        new_state = state.replace(
            params=params,
            opt_state=opt_state,
            env_state=env_state,
            key=key,
            update_step=state.update_step + 1,
        )
        return new_state, metrics
