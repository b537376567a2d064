"""The PPO optimisation loop shared by every learner: epochs x shuffled minibatches."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax


def make_optimizer(max_grad_norm: float) -> optax.GradientTransformation:
    """Clip by global norm, then Adam's scaling; the (annealed) lr is applied by the caller."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.scale_by_adam(eps=1e-5))


def ppo_epochs(
    loss_fn: Callable[[Any, Any], tuple[jnp.ndarray, Any]],
    tx: optax.GradientTransformation,
    params: Any,
    opt_state: Any,
    batch: Any,
    lr: jnp.ndarray,
    key: jax.Array,
    epochs: int,
    minibatches: int,
):
    """Run ``epochs`` passes of ``minibatches`` shuffled minibatches over ``batch``.

    ``batch`` is a pytree whose leaves share a leading sample axis; ``loss_fn(params,
    minibatch) -> (loss, info)``. Returns (params, opt_state, mean info).
    """
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    size = jax.tree.leaves(batch)[0].shape[0]

    def minibatch(carry, mb):
        p, o = carry
        (_, info), grads = grad_fn(p, mb)
        updates, o = tx.update(grads, o, p)
        p = optax.apply_updates(p, jax.tree.map(lambda u: -lr * u, updates))
        return (p, o), info

    def epoch(carry, epoch_key):
        perm = jax.random.permutation(epoch_key, size)
        shaped = jax.tree.map(lambda x: x[perm].reshape((minibatches, -1) + x.shape[1:]), batch)
        return jax.lax.scan(minibatch, carry, shaped)

    keys = jax.random.split(key, epochs)
    (params, opt_state), infos = jax.lax.scan(epoch, (params, opt_state), keys)
    return params, opt_state, jax.tree.map(jnp.mean, infos)


def annealed_lr(base_lr: jnp.ndarray, update_step: jnp.ndarray, num_updates: int, anneal: bool):
    """Linear anneal from ``base_lr`` to 0 over ``num_updates`` updates."""
    if not anneal:
        return base_lr
    return base_lr * (1.0 - update_step / num_updates)
