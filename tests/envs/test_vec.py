"""Optimistic resets and episode logging of the batched env."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.envs.vec import VecEnv, merge_resets, reset_slots


@pytest.mark.parametrize(
    "done",
    [
        [False] * 6,
        [False, True, False, False, False, False],  # fewer done than the pool
        [True, False, True, False, False, False],  # exactly the pool
        [True, True, False, True, True, True],  # more done than the pool
    ],
)
def test_merge_resets_gives_every_finished_env_a_pool_world(done):
    done = jnp.array(done)
    stepped = {"x": jnp.arange(6) * 10, "m": jnp.arange(12).reshape(6, 2)}
    pool = {"x": jnp.array([-1, -2]), "m": jnp.array([[-1, -1], [-2, -2]])}
    out = jax.jit(lambda d: merge_resets(d, stepped, pool, 2))(done)
    slots = np.asarray(reset_slots(done, 2))
    for i in range(6):
        if done[i]:
            assert int(out["x"][i]) == -(slots[i] + 1)
            assert out["m"][i].tolist() == [-(slots[i] + 1)] * 2
        else:
            assert int(out["x"][i]) == 10 * i and out["m"][i].tolist() == [2 * i, 2 * i + 1]
    if int(done.sum()) <= 2:  # each finished env gets its own world
        assert len({int(out["x"][i]) for i in range(6) if done[i]}) == int(done.sum())


@pytest.fixture(scope="module")
def vec(classic_env):
    v = VecEnv(classic_env, num_envs=8, reset_ratio=4)  # pool of 2 fresh worlds per step
    return v, jax.jit(v.reset), jax.jit(v.step)


@pytest.mark.parametrize("killed", [[5], [1, 3, 6], list(range(8))])
def test_optimistic_resets_leave_every_env_valid(vec, classic_env, killed):
    v, reset, step = vec
    vs = reset(jax.random.PRNGKey(0))
    for t in range(3):
        vs, _ = step(jax.random.PRNGKey(100 + t), vs, jnp.zeros(8, jnp.int32))
    dead = jnp.zeros(8, bool).at[jnp.array(killed)].set(True)
    health = jnp.where(dead, 0, vs.env_state.player_health)
    vs = vs.replace(env_state=vs.env_state.replace(player_health=health))
    old_maps = np.asarray(vs.env_state.map)
    new, info = step(jax.random.PRNGKey(7), vs, jnp.zeros(8, jnp.int32))
    assert np.asarray(info.done).tolist() == np.asarray(dead).tolist()
    st = new.env_state
    ts = np.asarray(st.timestep)
    for i in range(8):
        if dead[i]:
            assert ts[i] == 0 and int(st.player_health[i]) == 9
            assert int(new.episode_length[i]) == 0 and float(new.episode_return[i]) == 0
            assert int(info.episode_length[i]) == 4
            assert not np.array_equal(np.asarray(st.map[i]), old_maps[i])
        else:
            assert ts[i] == 4 and int(new.episode_length[i]) == 4
    assert (np.asarray(st.player_health) > 0).all()
    # obs and z of every env describe that env's current state
    seen = jax.vmap(classic_env.observe)(jax.vmap(classic_env._env.get_obs)(st), st)
    np.testing.assert_allclose(np.asarray(new.obs), np.asarray(seen.obs))
    np.testing.assert_allclose(np.asarray(new.z), np.asarray(seen.z))
    # z_next is the pre-reset state: the dead envs' health is zero there
    h = classic_env.registry.index("intrinsic:health")
    assert (np.asarray(info.z_next)[np.asarray(dead), h] <= 0).all()


@pytest.mark.parametrize("mask", [[False] * 5, [True, False, False, False, False], [True] * 5])
def test_replace_rows_takes_masked_rows_from_source(mask):
    from scalar.envs.vec import replace_rows

    mask = jnp.array(mask)
    target = {"a": jnp.arange(5), "b": jnp.zeros((5, 2))}
    source = {"a": -jnp.arange(5) - 1, "b": jnp.ones((5, 2))}
    out = jax.jit(lambda m: replace_rows(m, target, source, 2))(mask)
    want = np.where(np.asarray(mask), -np.arange(5) - 1, np.arange(5))
    assert out["a"].tolist() == want.tolist()
    assert out["b"][:, 0].tolist() == np.asarray(mask, float).tolist()
