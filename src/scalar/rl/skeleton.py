"""The PPO skeleton every PPO learner shares: rollout, bootstrap, GAE, epochs x minibatches.

:class:`PPOSkeleton` implements the jitted ``update(state) -> (state, metrics)`` once.
An algorithm fills in the hooks: how one env step acts (``step``), what the value of
the last observation is (``bootstrap``), the minibatch loss (``loss``), and, where it
needs to, how advantages are formed (RND adds an intrinsic stream), which parameters
the epochs train (SCALAR trains a compact copy of the plan's experts) and what
happens after the epochs (RND trains its predictor there too).

Minibatches are shuffled samples by default; a recurrent learner sets
``sequences = True`` and gets whole per-env sequences instead (truncated BPTT over
the rollout), with the recurrent state at the rollout's start beside them.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from scalar.envs.vec import reserve_counts
from scalar.rl import devices as devices_lib
from scalar.rl.chunk import MultiUpdate
from scalar.rl.config import Derived, PPOConfig, derive
from scalar.rl.ppo import Batch, compute_gae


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
class Runner:
    """What a rollout carries from step to step: the envs and the agent's memory."""

    env_state: Any  # VecEnvState (leaves (N, ...))
    memory: Any = ()  # recurrent state (N, H), or () for feed-forward agents


@struct.dataclass
class LearnerState:
    """Everything the update carries from one call to the next."""

    params: Any
    opt_state: Any
    runner: Runner
    hyper: PPOHyper
    key: jax.Array
    update_step: jnp.ndarray  # () int32
    horizon: jnp.ndarray
    """() float32: the updates the lr anneals over (the run's). Data, not a constant of the
    program, so runs that differ only in ``--frames`` share one compilation."""
    aux: Any = ()
    """Algorithm-specific state that is trained or tracked (RND's predictor, normalisers)."""


@struct.dataclass
class Rollout:
    """(T, N, ...) data of one rollout."""

    obs: jnp.ndarray  # (T, N, obs_dim) the observation each action was taken on
    actions: jnp.ndarray  # (T, N)
    log_probs: jnp.ndarray  # (T, N) behaviour log-probabilities
    values: jnp.ndarray  # (T, N) behaviour values, or (T, N, S) for S value streams
    rewards: jnp.ndarray  # (T, N)
    dones: jnp.ndarray  # (T, N) bool: the episode ended with this step
    extras: Any = ()  # the algorithm's per-step arrays (skill ids, next obs, episode starts)


@struct.dataclass
class EpisodeStats:
    """Per-step episode outputs of a rollout, stacked to (T, N, ...)."""

    done: jnp.ndarray
    episode_return: jnp.ndarray
    episode_length: jnp.ndarray
    achievements: jnp.ndarray  # (T, N, A) bool


def episode_stats(stats: EpisodeStats) -> dict[str, jnp.ndarray]:
    """Sums over finished episodes of a rollout; the host turns them into rates."""
    d = stats.done.astype(jnp.float32)
    return {
        "episodes": d.sum(),
        "return_sum": (d * stats.episode_return).sum(),
        "length_sum": (d * stats.episode_length).sum(),
        "achievement_counts": (d[..., None] * stats.achievements).sum((0, 1)),
    }


def sample_action(key: jax.Array, logits: jnp.ndarray):
    """(action, log-probability) sampled from categorical ``logits`` (N, A)."""
    action = jax.random.categorical(key, logits)
    log_p = jax.nn.log_softmax(logits)
    return action, jnp.take_along_axis(log_p, action[:, None], axis=-1)[:, 0]


def make_optimizer(max_grad_norm: float) -> optax.GradientTransformation:
    """Clip by global norm, then Adam's scaling; the (annealed) lr is applied by the caller."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.scale_by_adam(eps=1e-5))


def annealed_lr(base_lr: jnp.ndarray, update_step: jnp.ndarray, num_updates, anneal: bool):
    """Linear anneal from ``base_lr`` to 0 over ``num_updates`` updates."""
    if not anneal:
        return base_lr
    return base_lr * (1.0 - update_step / num_updates)


def scale_by_lr(updates: Any, lr: Any) -> Any:
    """``-lr * updates``; ``lr`` is a scalar or a tree prefix of ``updates`` (per group)."""
    return jax.tree.map(lambda rate, group: jax.tree.map(lambda u: -rate * u, group), lr, updates)


def minibatches(batch: Any, key: jax.Array, count: int, sequences: bool) -> Any:
    """``batch`` shuffled and split into ``count`` minibatches along a new leading axis.

    Samples: every leaf is (B, ...) and samples are permuted. Sequences: ``batch`` is
    (steps, starts) with step leaves (T, N, ...) and start leaves (N, ...); envs are
    permuted, so each minibatch holds whole sequences (T, N / count, ...).
    """
    if not sequences:
        size = jax.tree.leaves(batch)[0].shape[0]
        perm = jax.random.permutation(key, size)
        return jax.tree.map(lambda x: x[perm].reshape((count, -1) + x.shape[1:]), batch)
    steps, starts = batch
    envs = jax.tree.leaves(starts)[0].shape[0]
    perm = jax.random.permutation(key, envs)

    def split_steps(x):
        x = x[:, perm].reshape((x.shape[0], count, -1) + x.shape[2:])
        return jnp.swapaxes(x, 0, 1)

    return (
        jax.tree.map(split_steps, steps),
        jax.tree.map(lambda x: x[perm].reshape((count, -1) + x.shape[1:]), starts),
    )


def ppo_epochs(
    loss_fn, tx, params, opt_state, batch, lr, key, epochs: int, count: int, sequences: bool = False
):
    """``epochs`` passes of ``count`` shuffled minibatches; returns (params, opt_state, info).

    ``loss_fn(params, minibatch) -> (loss, info)``; ``info`` is averaged over all
    minibatches of all epochs.
    """
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def minibatch(carry, mb):
        p, o = carry
        (_, info), grads = grad_fn(p, mb)
        updates, o = tx.update(grads, o, p)
        return (optax.apply_updates(p, scale_by_lr(updates, lr)), o), info

    def epoch(carry, epoch_key):
        return jax.lax.scan(minibatch, carry, minibatches(batch, epoch_key, count, sequences))

    (params, opt_state), infos = jax.lax.scan(
        epoch, (params, opt_state), jax.random.split(key, epochs)
    )
    return params, opt_state, jax.tree.map(jnp.mean, infos)


class NonFiniteError(RuntimeError):
    """An update produced a non-finite loss or parameters (it was discarded)."""


def all_finite(tree: Any) -> jnp.ndarray:
    """Whether every float in ``tree`` is finite (a scalar bool)."""
    floats = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    return _all_finite(floats) if floats else jnp.bool_(True)


@jax.custom_batching.custom_vmap
def _all_finite(floats: list) -> jnp.ndarray:
    # per leaf, then one verdict: no copy of the floats. It has one consumer, the
    # conditional of ``finite_or``/``keep_if_finite``.
    return jnp.all(jnp.stack([jnp.isfinite(x).all() for x in floats]))


@_all_finite.def_vmap
def _all_finite_batched(axis_size: int, in_batched: tuple, floats: list):
    # Vmapped (seeds in one program) the conditional becomes a select per leaf, and XLA
    # copies a cheap chain of per-leaf verdicts into every one of them (65k ``and``s in
    # a tiny PPO-TRXL update). One reduction over all the floats is not copied.
    (batched,) = in_batched  # one flag per float, as ``floats`` is the one argument
    rows = [
        x.reshape(axis_size, -1) if b else jnp.broadcast_to(x.reshape(1, -1), (axis_size, x.size))
        for x, b in zip(floats, batched, strict=True)
    ]
    return jnp.isfinite(jnp.concatenate(rows, axis=1)).all(axis=1), True


def finite_or(new, old, loss: Any):
    """(``new`` if the loss and ``new``'s floats are all finite, else ``old``; finite).

    ``new`` and ``old`` are trees of one structure. One NaN in a shared layer would
    reach every expert, and the checkpoint after it, so such an update never lands.
    A conditional, not a select per leaf: the verdict is taken once."""
    ok = all_finite((loss, new))
    return jax.lax.cond(ok, lambda: new, lambda: old), ok


def keep_if_finite(new, old, loss: Any, fields=("params", "opt_state", "aux")):
    """``new`` with ``fields`` taken from ``old`` unless the loss and the new parameters
    are all finite; returns (state, finite)."""
    ok = all_finite((loss, new.params))
    names = [f for f in fields if hasattr(new, f)]
    kept = jax.lax.cond(
        ok, lambda: [getattr(new, f) for f in names], lambda: [getattr(old, f) for f in names]
    )
    return new.replace(**dict(zip(names, kept))), ok


def check_finite(metrics: dict, update: int) -> None:
    """Host side: stop a run whose update came back non-finite (see ``keep_if_finite``)."""
    if float(metrics.get("nonfinite", 0.0)):
        raise NonFiniteError(
            f"update {update} produced a non-finite loss or parameters; it was discarded, "
            "nothing saved holds it (lower the learning rate or check the inputs)"
        )


def flatten_steps(tree: Any) -> Any:
    """(T, N, ...) leaves -> (T * N, ...)."""
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)


class PPOSkeleton(MultiUpdate):
    """The one PPO update. Subclasses implement ``step``, ``bootstrap`` and ``loss``.

    Hooks and their defaults:

    - ``step(state, runner, key) -> (runner, Rollout of one step, stats)``: act and
      step the envs; ``stats`` is any pytree, stacked over the rollout for ``metrics``.
    - ``bootstrap(state, runner) -> values (N,)``: value of the last observation.
    - ``advantages(state, rollout, last_value) -> (state, rollout, adv, targets)``: GAE
      (a learner may add per-step data to ``rollout.extras`` for its batch).
    - ``batch(state, rollout, adv, targets)``: what the minibatches are cut from.
    - ``trainable(state) -> (params, opt_state)`` and
      ``after_epochs(state, params, opt_state, batch, key) -> state``: what the epochs
      train and how the result goes back into the state.
    - ``loss(state, params, minibatch) -> (loss, info)``.
    - ``metrics(state, rollout, stats) -> dict``.
    """

    sequences: bool = False
    """True: minibatches of whole per-env sequences (recurrent learners)."""

    def __init__(self, config: PPOConfig, total_frames: int):
        self.config = config
        self.derived: Derived = derive(config, total_frames)
        self.tx = self.make_tx()
        self.trace_count = 0
        self.mesh = None
        """Set by ``place``: the devices the envs are split over (None: the default one)."""
        self.update = self._jitted_update = jax.jit(self._update, donate_argnums=0)
        self.update_seeds = jax.jit(jax.vmap(self._update), donate_argnums=0)
        """One update of several seeds' states stacked on a leading axis (one program)."""

    def make_tx(self) -> optax.GradientTransformation:
        return make_optimizer(self.config.max_grad_norm)

    # -- devices ----------------------------------------------------------------------
    def place(self, state, devices: int | None = None):
        """``state`` over ``devices`` (None: all): the envs split, the rest replicated
        (``scalar.rl.devices``). Later updates keep that layout."""
        self.mesh = devices_lib.env_mesh(devices, self.config.num_envs)
        jitted = self._jitted_update

        def update(state):
            # a no-op for leaves already in place; moves what host-side code replaced
            return jitted(jax.device_put(state, self.state_layout(state)))

        self.update = update
        return jax.device_put(state, self.state_layout(state))

    def state_layout(self, state):
        return devices_lib.layout(state, self.mesh, self.runner_of, self.with_runner)

    def keep_layout(self, state):
        """Inside the update: the output state laid out as ``place`` put the input."""
        if self.mesh is None:
            return state
        return jax.lax.with_sharding_constraint(state, self.state_layout(state))

    # -- hooks with defaults ----------------------------------------------------------
    def runner_of(self, state) -> Any:
        return state.runner

    def with_runner(self, state, runner):
        return state.replace(runner=runner)

    def ppo_hyper(self, state) -> PPOHyper:
        return state.hyper

    def advantages(self, state, rollout: Rollout, last_value):
        h = self.ppo_hyper(state)
        adv, targets = compute_gae(
            rollout.rewards, rollout.values, rollout.dones, last_value, h.gamma, h.gae_lambda
        )
        return state, rollout, adv, targets

    def batch(self, state, rollout: Rollout, adv, targets):
        return flatten_steps(
            Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        )

    def trainable(self, state):
        return state.params, state.opt_state

    def after_epochs(self, state, params, opt_state, batch, key):
        return state.replace(params=params, opt_state=opt_state)

    def metrics(self, state, rollout: Rollout, stats) -> dict:
        return {
            **episode_stats(stats),
            "reward_mean": rollout.rewards.mean(),
            "value_mean": rollout.values.mean(),
        }

    # -- the update -------------------------------------------------------------------
    def collect(self, state, key):
        """``num_steps`` of ``step``; returns (runner, Rollout (T, N, ...), stats)."""

        def one(runner, step_key):
            runner, data, stats = self.step(state, runner, step_key)
            return runner, (data, stats)

        keys = jax.random.split(key, self.config.num_steps)
        runner, (rollout, stats) = jax.lax.scan(one, self.runner_of(state), keys)
        return runner, rollout, stats

    def _update(self, state):
        self.trace_count += 1  # runs only while tracing
        key, roll_key, epoch_key, after_key = jax.random.split(state.key, 4)
        runner, rollout, stats = self.collect(state, roll_key)
        last_value = self.bootstrap(state, runner)
        state = self.with_runner(state, runner)
        state, rollout, adv, targets = self.advantages(state, rollout, last_value)
        batch = self.batch(state, rollout, adv, targets)
        cfg = self.config
        lr = annealed_lr(
            self.ppo_hyper(state).lr, state.update_step, self.anneal_horizon(state), cfg.anneal_lr
        )
        trained = self.trainable(state)
        params, opt_state, loss = ppo_epochs(
            lambda p, mb: self.loss(state, p, mb),
            self.tx,
            *trained,
            batch,
            self.learning_rates(state, lr),
            epoch_key,
            cfg.update_epochs,
            cfg.num_minibatches,
            self.sequences,
        )
        # Guard only what the epochs trained (for SCALAR, the plan's experts), not the
        # whole state: a discarded update writes the trained values back unchanged.
        (params, opt_state), finite = finite_or((params, opt_state), trained, loss)
        state = self.after_epochs(state, params, opt_state, batch, after_key)
        metrics = self.metrics(state, rollout, stats) | {"loss": loss._asdict(), "lr": lr}
        metrics |= reserve_counts(runner)
        metrics["nonfinite"] = (~finite).astype(jnp.float32)
        state = state.replace(key=key, update_step=state.update_step + 1)
        return self.keep_layout(state), metrics

    def anneal_horizon(self, state):
        """Updates over which the lr anneals to 0: the run's (SCALAR: the skill's budget)."""
        return state.horizon

    def horizon(self) -> jnp.ndarray:
        """The run's number of updates, as the state carries it."""
        return jnp.float32(self.derived.num_updates)

    def learning_rates(self, state, lr):
        """The lr the epochs apply: a scalar, or a prefix tree of the trained params."""
        return lr

    # -- required ---------------------------------------------------------------------
    def step(self, state, runner, key):
        raise NotImplementedError

    def bootstrap(self, state, runner):
        raise NotImplementedError

    def loss(self, state, params, minibatch):
        raise NotImplementedError
