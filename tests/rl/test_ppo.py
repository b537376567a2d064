"""GAE and the PPO loss against plain-Python references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.rl.ppo import Batch, compute_gae, ppo_loss


def gae_reference(rewards, values, dones, last_value, gamma, lam):
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for n in range(N):
        running = 0.0
        for t in reversed(range(T)):
            next_v = last_value[n] if t == T - 1 else values[t + 1, n]
            nonterminal = 1.0 - dones[t, n]
            g = gamma[t, n] if np.ndim(gamma) else gamma
            delta = rewards[t, n] + g * next_v * nonterminal - values[t, n]
            running = delta + g * lam * nonterminal * running
            adv[t, n] = running
    return adv, adv + values


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gae_matches_python_loop(seed):
    rng = np.random.default_rng(seed)
    T, N = 17, 5
    rewards = rng.normal(size=(T, N))
    values = rng.normal(size=(T, N))
    dones = rng.random((T, N)) < 0.2
    last = rng.normal(size=N)
    adv, tgt = compute_gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(dones), jnp.asarray(last), 0.97, 0.8
    )
    ref_adv, ref_tgt = gae_reference(rewards, values, dones.astype(float), last, 0.97, 0.8)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tgt, ref_tgt, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_gae_with_a_discount_per_step_matches_python_loop(seed):
    """SCALAR's skills may each have their own discount: step t discounts by its own."""
    rng = np.random.default_rng(seed)
    T, N = 19, 4
    rewards, values = rng.normal(size=(T, N)), rng.normal(size=(T, N))
    dones = rng.random((T, N)) < 0.15
    last = rng.normal(size=N)
    gamma = np.where(rng.random((T, N)) < 0.5, 0.99, 0.997)
    adv, tgt = compute_gae(
        jnp.asarray(rewards),
        jnp.asarray(values),
        jnp.asarray(dones),
        jnp.asarray(last),
        jnp.asarray(gamma, jnp.float32),
        0.8,
    )
    ref_adv, ref_tgt = gae_reference(rewards, values, dones.astype(float), last, gamma, 0.8)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tgt, ref_tgt, rtol=1e-5, atol=1e-5)
    # not what one discount for all gives
    uniform, _ = compute_gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(dones), jnp.asarray(last), 0.99, 0.8
    )
    assert not np.allclose(adv, uniform, atol=1e-4)


def test_gae_does_not_bootstrap_across_done():
    rewards = jnp.array([[1.0], [0.0]])
    values = jnp.array([[0.0], [100.0]])
    dones = jnp.array([[True], [False]])
    adv, _ = compute_gae(rewards, values, dones, jnp.array([0.0]), 0.99, 0.95)
    assert float(adv[0, 0]) == pytest.approx(1.0)  # the 100 of the next episode is not seen


def loss_reference(logits, values, b: Batch, clip, vf, ent):
    logits, values = np.asarray(logits, float), np.asarray(values, float)
    adv = np.asarray(b.advantages, float)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    logp_all = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    logp = logp_all[np.arange(len(b.actions)), np.asarray(b.actions)]
    ratio = np.exp(logp - np.asarray(b.log_probs))
    pg = -np.minimum(ratio * adv, np.clip(ratio, 1 - clip, 1 + clip) * adv).mean()
    old_v, tgt = np.asarray(b.values, float), np.asarray(b.targets, float)
    v_clip = old_v + np.clip(values - old_v, -clip, clip)
    vloss = 0.5 * np.maximum((values - tgt) ** 2, (v_clip - tgt) ** 2).mean()
    entropy = -(np.exp(logp_all) * logp_all).sum(-1).mean()
    return pg + vf * vloss - ent * entropy, pg, vloss, entropy


def test_ppo_loss_matches_reference():
    key = jax.random.PRNGKey(0)
    k = jax.random.split(key, 7)
    B, A = 64, 6
    logits = jax.random.normal(k[0], (B, A))
    values = jax.random.normal(k[1], (B,))
    batch = Batch(
        obs=jnp.zeros((B, 1)),
        actions=jax.random.randint(k[2], (B,), 0, A),
        log_probs=jax.random.normal(k[3], (B,)) * 0.3 - 1.8,
        values=jax.random.normal(k[4], (B,)),
        advantages=jax.random.normal(k[5], (B,)),
        targets=jax.random.normal(k[6], (B,)),
    )
    total, info = ppo_loss(logits, values, batch, 0.2, 0.5, 0.01)
    ref_total, ref_pg, ref_v, ref_ent = loss_reference(logits, values, batch, 0.2, 0.5, 0.01)
    np.testing.assert_allclose(float(total), ref_total, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(float(info.policy), ref_pg, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(float(info.value), ref_v, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(float(info.entropy), ref_ent, rtol=1e-4, atol=1e-6)


def test_ppo_loss_sums_the_value_losses_of_several_streams():
    """RND's extrinsic and intrinsic critics: one clipped value loss per stream, added."""
    k = jax.random.split(jax.random.PRNGKey(1), 5)
    B, A = 32, 4
    logits = jax.random.normal(k[0], (B, A))
    values = jax.random.normal(k[1], (B, 2))
    batch = Batch(
        obs=jnp.zeros((B, 1)),
        actions=jnp.zeros(B, jnp.int32),
        log_probs=jnp.full(B, -np.log(4.0)),
        values=jax.random.normal(k[2], (B, 2)),
        advantages=jax.random.normal(k[3], (B,)),
        targets=jax.random.normal(k[4], (B, 2)),
    )
    _, both = ppo_loss(logits, values, batch, 0.2, 0.5, 0.0)
    per_stream = []
    for s in range(2):
        one = batch._replace(values=batch.values[:, s], targets=batch.targets[:, s])
        per_stream.append(float(ppo_loss(logits, values[:, s], one, 0.2, 0.5, 0.0)[1].value))
    np.testing.assert_allclose(float(both.value), sum(per_stream), rtol=1e-5)
    np.testing.assert_allclose(
        float(both.policy),
        float(ppo_loss(logits, values[:, 0], one, 0.2, 0.5, 0.0)[1].policy),
        rtol=1e-6,
    )
