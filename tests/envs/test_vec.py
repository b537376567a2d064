"""Resets (optimistic, and from the reserve of fresh worlds) and episode logging of the
batched env."""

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


@pytest.fixture(scope="module", params=[0, 4], ids=["optimistic", "reserve"])
def vec(classic_env, request):
    # batches of 2 fresh worlds; reserve 0: a batch every step, 4: a ring of 4 worlds
    v = VecEnv(classic_env, num_envs=8, reset_ratio=4, reset_reserve=request.param)
    return v, jax.jit(v.reset), jax.jit(v.step)


@pytest.mark.parametrize("killed", [[5], [1, 3, 6], list(range(8))])
def test_resets_leave_every_env_valid(vec, classic_env, killed):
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


class ToyVec(VecEnv):
    """The reserve's bookkeeping over toy worlds: each world is a random id."""

    def __init__(self, num_envs: int, batch: int, size: int):
        self.num_envs, self.num_resets, self.reserve_size = num_envs, batch, size

    def _fresh(self, key, count):
        ids = jax.random.randint(key, (count,), 1, 2**30)
        return {"id": ids}, {"id2": 2 * ids}


def test_reserve_hands_out_each_world_once_and_shares_only_past_its_stock():
    v = ToyVec(num_envs=8, batch=2, size=4)
    renew = jax.jit(v.renew)
    reserve = v.full_reserve(jax.random.PRNGKey(0))
    ring = [int(i) for i in reserve.env_state["id"]]
    stepped = ({"id": -jnp.arange(1, 9)}, {"id2": -2 * jnp.arange(1, 9)})

    def step(key, done):
        nonlocal reserve
        (states, seen), reserve = renew(jax.random.PRNGKey(key), reserve, jnp.array(done), stepped)
        ids = [int(i) for i in states["id"]]
        assert [2 * i for i in ids] == [int(i) for i in seen["id2"]]  # rows move together
        return ids

    # two finish: they take the first two worlds, the others keep their state
    ids = step(1, [1, 0, 1, 0, 0, 0, 0, 0])
    assert (ids[0], ids[2]) == (ring[0], ring[1]) and ids[1] == -2 and ids[7] == -8
    assert (int(reserve.head), int(reserve.count), int(reserve.shared)) == (2, 2, 0)
    assert int(reserve.generated) == 4  # the ring was full: nothing generated
    # none finish: a batch of 2 fits, so it is generated
    step(2, [0] * 8)
    assert (int(reserve.count), int(reserve.generated)) == (4, 6)
    # all 8 finish: the 4 unused worlds go to the first 4, the next 4 share them
    ids = step(3, [1] * 8)
    assert ids[:4] == ring[2:] + [int(i) for i in reserve.env_state["id"][:2]]
    assert ids[4:] == ids[:4]
    assert (int(reserve.count), int(reserve.shared)) == (0, 4)
    # an empty ring is refilled before anyone takes from it
    ids = step(4, [0, 1, 0, 0, 0, 0, 0, 0])
    assert ids[1] not in ring and ids[1] > 0
    assert (int(reserve.count), int(reserve.generated), int(reserve.shared)) == (1, 8, 4)


def test_reserve_over_many_steps_gives_every_episode_its_own_world():
    v = ToyVec(num_envs=16, batch=2, size=8)
    renew = jax.jit(v.renew)
    reserve = v.full_reserve(jax.random.PRNGKey(0))
    stepped = ({"id": jnp.zeros(16, jnp.int32)}, {"id2": jnp.zeros(16, jnp.int32)})
    rng = np.random.default_rng(0)
    handed = []
    for t in range(300):
        done = rng.random(16) < 0.05  # about 0.8 finish per step; a batch holds 2
        (states, _), reserve = renew(jax.random.PRNGKey(t), reserve, jnp.array(done), stepped)
        handed += [int(i) for i in np.asarray(states["id"])[done]]
    assert int(reserve.shared) == 0 and len(set(handed)) == len(handed)
    assert int(reserve.generated) - int(reserve.count) == len(handed)
    # about one world generated per episode, not a batch per step (600)
    assert int(reserve.generated) <= len(handed) + 8 + 2


def test_a_run_recorded_before_the_reserve_keeps_optimistic_resets(classic_env):
    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.rl.algorithm import config_from_dict

    old = {"name": "classic", "radius": 12, "k_nearest": 2, "reset_ratio": 16, "recipes": None}
    assert EnvConfig.from_dict(old).reset_reserve == 0
    legacy = config_from_dict(EnvConfig, EnvConfig.recorded(old))
    assert legacy.reset_reserve == 0
    assert VecEnv(CraftaxEnv(legacy), 64).reserve_size == 0
    # what a run records now comes back as it was
    assert EnvConfig.from_dict(EnvConfig().to_dict()) == EnvConfig()
    assert VecEnv(classic_env, 64).reserve_size == 16
    assert VecEnv(classic_env, 8).reserve_size == 2  # two batches of one, at the least
    with pytest.raises(ValueError, match="reset_reserve"):
        EnvConfig(reset_reserve=-1)


def test_learners_on_equal_envs_share_one_traced_reset(classic_env):
    """Every learner on an equal VecEnv reuses one jitted reset: Craftax's world
    generation is traced and lowered once a process, not once a learner."""
    from dataclasses import replace

    from scalar.algos.ppo_fc import PPOFCLearner
    from scalar.algos.pqn import ALGORITHM as PQN
    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.rl.config import PPO_SMOKE

    a = PPOFCLearner(classic_env, PPO_SMOKE, 10**6)
    b = PPOFCLearner(CraftaxEnv(EnvConfig("classic")), PPO_SMOKE, 10**6)  # equal, not same
    q = PQN.make_learner(classic_env, PQN.preset("smoke", num_envs=PPO_SMOKE.num_envs), 10**6)
    assert a._reset_envs is b._reset_envs is q._reset_envs
    a._reset_envs(jax.random.PRNGKey(0))
    b._reset_envs(jax.random.PRNGKey(1))
    assert a._reset_envs._cache_size() == 1
    wider = PPOFCLearner(classic_env, replace(PPO_SMOKE, num_envs=2 * PPO_SMOKE.num_envs), 10**6)
    assert wider._reset_envs is not a._reset_envs
