"""The Q-learning skeleton PQN and PQN-RNN share: rollout, targets, epochs x minibatches.

:class:`QSkeleton` implements the jitted ``update(state) -> (state, metrics)`` once, as
:class:`~scalar.rl.skeleton.PPOSkeleton` does for PPO. A learner fills in ``step``
(act epsilon-greedily and step the envs), ``batch`` (what the minibatches are cut
from, targets included where they are fixed before the epochs) and ``loss``.

The network's variables are ``{"params": ..., "batch_stats": ...}``: the optimiser
trains ``params``; ``batch_stats`` (BatchRenorm's running moments) come back from
every training forward pass, so they are updated once per gradient step.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from scalar.envs.vec import reserve_counts
from scalar.rl.chunk import MultiUpdate
from scalar.rl.config import Derived, derive
from scalar.rl.q_learning import QConfig, check_config, epsilon, make_q_optimizer
from scalar.rl.skeleton import (
    Runner,
    annealed_lr,
    episode_stats,
    keep_if_finite,
    minibatches,
    scale_by_lr,
)


@struct.dataclass
class QState:
    """Everything the update carries from one call to the next."""

    params: Any  # flax variables: {"params": ..., "batch_stats": ...}
    opt_state: Any
    runner: Runner
    key: jax.Array
    update_step: jnp.ndarray  # () int32
    horizon: jnp.ndarray
    """() float32: the run's number of updates, which ε and the lr decay over (data, so
    runs that differ only in ``--frames`` share one compilation)."""


@struct.dataclass
class QRollout:
    """(T, N, ...) data of one rollout."""

    obs: jnp.ndarray  # (T, N, obs_dim) the observation each action was taken on
    actions: jnp.ndarray  # (T, N)
    rewards: jnp.ndarray  # (T, N)
    dones: jnp.ndarray  # (T, N) bool: the episode ended with this step
    q_values: jnp.ndarray  # (T, N, A) behaviour Q-values (running-average norms)
    extras: Any = ()  # the learner's per-step arrays (next obs, episode starts, last actions)


def with_batch_stats(variables: dict, params: Any, batch_stats: Any) -> dict:
    """``variables`` with new trained ``params`` and BatchRenorm moments."""
    out = dict(variables)
    out["params"] = params
    if batch_stats is not None:
        out["batch_stats"] = batch_stats
    return out


class QSkeleton(MultiUpdate):
    """The one PQN update. Subclasses implement ``step``, ``batch`` and ``loss``.

    - ``step(state, runner, key, eps) -> (runner, QRollout of one step, stats)``.
    - ``batch(state, rollout) -> minibatch source``: samples (leaves (B, ...)) or, with
      ``sequences``, (steps (T, N, ...), starts (N, ...)).
    - ``loss(params, variables, minibatch) -> (loss, (info dict, new batch_stats))``.
    """

    sequences: bool = False

    def __init__(self, config: QConfig, total_frames: int):
        check_config(config)
        self.config = config
        self.derived: Derived = derive(config, total_frames)
        self.tx = make_q_optimizer(config.max_grad_norm)
        self.trace_count = 0
        self.update = jax.jit(self._update, donate_argnums=0)
        self.update_seeds = jax.jit(jax.vmap(self._update), donate_argnums=0)
        """One update of several seeds' states stacked on a leading axis (one program)."""

    def new_state(self, variables: dict, runner: Runner, key: jax.Array) -> QState:
        return QState(
            params=variables,
            opt_state=self.tx.init(variables["params"]),
            runner=runner,
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            horizon=jnp.float32(self.derived.num_updates),
        )

    def collect(self, state: QState, key: jax.Array, eps: jnp.ndarray):
        def one(runner, step_key):
            runner, data, stats = self.step(state, runner, step_key, eps)
            return runner, (data, stats)

        keys = jax.random.split(key, self.config.num_steps)
        runner, (rollout, stats) = jax.lax.scan(one, state.runner, keys)
        return runner, rollout, stats

    def train_epochs(self, state: QState, batch: Any, lr: jnp.ndarray, key: jax.Array):
        """``update_epochs`` passes of ``num_minibatches`` shuffled minibatches."""
        cfg = self.config

        def minibatch(carry, mb):
            variables, opt_state = carry
            grad_fn = jax.value_and_grad(self.loss, has_aux=True)
            (_, (info, batch_stats)), grads = grad_fn(variables["params"], variables, mb)
            updates, opt_state = self.tx.update(grads, opt_state, variables["params"])
            params = optax.apply_updates(variables["params"], scale_by_lr(updates, lr))
            return (with_batch_stats(variables, params, batch_stats), opt_state), info

        def epoch(carry, epoch_key):
            mbs = minibatches(batch, epoch_key, cfg.num_minibatches, self.sequences)
            return jax.lax.scan(minibatch, carry, mbs)

        (variables, opt_state), infos = jax.lax.scan(
            epoch, (state.params, state.opt_state), jax.random.split(key, cfg.update_epochs)
        )
        return variables, opt_state, jax.tree.map(jnp.mean, infos)

    def _update(self, state: QState):
        self.trace_count += 1  # runs only while tracing
        cfg, num_updates = self.config, state.horizon
        key, roll_key, epoch_key = jax.random.split(state.key, 3)
        eps = epsilon(cfg, state.update_step, num_updates)
        runner, rollout, stats = self.collect(state, roll_key, eps)
        state = state.replace(runner=runner)
        batch = self.batch(state, rollout)
        lr = annealed_lr(jnp.float32(cfg.lr), state.update_step, num_updates, cfg.anneal_lr)
        variables, opt_state, info = self.train_epochs(state, batch, lr, epoch_key)
        metrics = {
            **episode_stats(stats),
            "reward_mean": rollout.rewards.mean(),
            "q_mean": rollout.q_values.max(-1).mean(),
            "epsilon": eps,
            "lr": lr,
            "loss": info,
            **reserve_counts(runner),
        }
        new = state.replace(params=variables, opt_state=opt_state)
        state, finite = keep_if_finite(new, state, info)
        metrics["nonfinite"] = (~finite).astype(jnp.float32)
        return state.replace(key=key, update_step=state.update_step + 1), metrics

    # -- required ---------------------------------------------------------------------
    def step(self, state, runner, key, eps):
        raise NotImplementedError

    def batch(self, state, rollout: QRollout):
        raise NotImplementedError

    def loss(self, params, variables, minibatch):
        raise NotImplementedError
