"""GAE and the clipped PPO loss: small pure functions (tested against references)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Batch(NamedTuple):
    """One flattened slice of rollout data for the PPO loss."""

    obs: jnp.ndarray  # (B, obs_dim)
    actions: jnp.ndarray  # (B,)
    log_probs: jnp.ndarray  # (B,) behaviour log-probabilities
    values: jnp.ndarray  # (B,) behaviour values
    advantages: jnp.ndarray  # (B,)
    targets: jnp.ndarray  # (B,) value targets (advantages + values)


class LossInfo(NamedTuple):
    total: jnp.ndarray
    policy: jnp.ndarray
    value: jnp.ndarray
    entropy: jnp.ndarray
    approx_kl: jnp.ndarray
    clip_frac: jnp.ndarray


def compute_gae(
    rewards: jnp.ndarray,
    values: jnp.ndarray,
    dones: jnp.ndarray,
    last_value: jnp.ndarray,
    gamma: float | jnp.ndarray,
    gae_lambda: float,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Generalised advantage estimates over a (T, ...) rollout.

    ``dones[t]`` marks that the episode ended with step t, so step t does not
    bootstrap from ``values[t + 1]`` (which belongs to a new episode). ``gamma`` is a
    scalar, or one per step shaped like ``rewards`` (step t discounts what follows it
    by its own: SCALAR's skills may each have theirs).
    Returns (advantages, targets), each shaped like ``rewards``.
    """
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    not_done = 1.0 - dones.astype(jnp.float32)
    gamma = jnp.broadcast_to(jnp.asarray(gamma, jnp.float32), rewards.shape)
    deltas = rewards + gamma * next_values * not_done - values

    def backward(carry, inputs):
        delta, mask, discount = inputs
        carry = delta + discount * gae_lambda * mask * carry
        return carry, carry

    _, advantages = jax.lax.scan(
        backward, jnp.zeros_like(last_value), (deltas, not_done, gamma), reverse=True
    )
    return advantages, advantages + values


def categorical_log_prob(logits: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
    log_p = jax.nn.log_softmax(logits)
    return jnp.take_along_axis(log_p, actions[..., None], axis=-1)[..., 0]


def categorical_entropy(logits: jnp.ndarray) -> jnp.ndarray:
    log_p = jax.nn.log_softmax(logits)
    return -(jnp.exp(log_p) * log_p).sum(-1)


def ppo_loss(
    logits: jnp.ndarray,
    values: jnp.ndarray,
    batch: Batch,
    clip_eps: float,
    vf_coef: float,
    ent_coef: float,
    mask: jnp.ndarray | None = None,
) -> tuple[jnp.ndarray, LossInfo]:
    """Clipped PPO objective with a clipped value loss and an entropy bonus.

    Advantages are normalised over the minibatch. ``values`` and the batch's value
    fields may carry a trailing axis of several value streams (RND's extrinsic and
    intrinsic); their clipped losses are summed. ``mask`` (B,) leaves samples out of
    every term (and of the normalisation); None keeps them all.
    """
    if mask is None:
        mean = jnp.mean
        adv = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
    else:
        weight = mask.astype(jnp.float32)
        total_weight = jnp.maximum(weight.sum(), 1.0)

        def mean(x):
            return (x * weight).sum() / total_weight

        centred = batch.advantages - mean(batch.advantages)
        adv = centred / (jnp.sqrt(mean(centred**2)) + 1e-8)

    log_prob = categorical_log_prob(logits, batch.actions)
    log_ratio = log_prob - batch.log_probs
    ratio = jnp.exp(log_ratio)
    pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps) * adv)
    policy_loss = mean(pg)

    v_clipped = batch.values + jnp.clip(values - batch.values, -clip_eps, clip_eps)
    v_loss = jnp.maximum((values - batch.targets) ** 2, (v_clipped - batch.targets) ** 2)
    if v_loss.ndim > adv.ndim:  # several value streams: their losses add
        v_loss = v_loss.sum(-1)
    value_loss = 0.5 * mean(v_loss)

    entropy = mean(categorical_entropy(logits))
    total = policy_loss + vf_coef * value_loss - ent_coef * entropy
    info = LossInfo(
        total=total,
        policy=policy_loss,
        value=value_loss,
        entropy=entropy,
        approx_kl=mean((ratio - 1) - log_ratio),
        clip_frac=mean((jnp.abs(ratio - 1) > clip_eps).astype(jnp.float32)),
    )
    return total, info
