"""PPO-RND: the bonus falls where the predictor has trained and stays high elsewhere."""

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos.ppo_rnd import PPORNDLearner, RNDConfig, RunningMoments, novelty


def test_running_moments_match_numpy():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=(3, 500, 4)).astype(np.float32)
    m = RunningMoments.zeros((4,))
    for chunk in x:
        m = m.update(jnp.asarray(chunk))
    flat = x.reshape(-1, 4)
    np.testing.assert_allclose(m.mean, flat.mean(0), rtol=1e-3)
    np.testing.assert_allclose(m.var, flat.var(0), rtol=1e-2)


def test_bonus_falls_on_trained_observations_and_stays_high_on_novel_ones(constant_reward):
    cfg = RNDConfig(
        num_envs=16,
        num_steps=16,
        num_minibatches=2,
        hidden=16,
        lr=1e-3,
        rnd_hidden=32,
        anneal_lr=False,
    )
    learner = PPORNDLearner(None, cfg, total_frames=16 * 16 * 80, vec=constant_reward(16))
    state = learner.init(jax.random.PRNGKey(0))
    familiar = jnp.ones((8, 1))  # the probe env's only observation
    novel = jnp.linspace(-40.0, 40.0, 8)[:, None]

    def bonus(state, obs):
        aux = state.aux
        normed = learner.normalise(aux.obs_moments, obs)
        return float(novelty(aux.target, aux.predictor, learner.rnd, normed).mean())

    state, _ = learner.update(state)  # the normaliser has now seen the observations
    before = bonus(state, familiar)
    for _ in range(80):
        state, metrics = learner.update(state)
    after_familiar, after_novel = bonus(state, familiar), bonus(state, novel)
    assert after_familiar < 0.1 * before
    assert after_novel > 10 * after_familiar
    assert np.isfinite(float(metrics["intrinsic_reward_mean"]))
    assert learner.trace_count == 1
