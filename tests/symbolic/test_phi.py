"""phi(s) on hand-built Craftax states."""

import jax
import jax.numpy as jnp
import numpy as np

from scalar.symbolic.registry import UNSEEN_DISTANCE

GRASS, TREE, TABLE = 2, 5, 11


def _z(env, observe, state):
    base = env._env.get_obs(state)
    seen = observe(base, state)
    return dict(zip(env.registry.names, np.asarray(seen.z).tolist())), np.asarray(seen.obs)


def test_classic_hand_built_state(classic_env, classic_reset, classic_observe):
    _, state = classic_reset(jax.random.PRNGKey(3))
    r, c = (int(v) for v in state.player_position)
    grid = jnp.full(state.map.shape, GRASS, state.map.dtype)
    grid = grid.at[r + 2, c + 1].set(TABLE).at[r, c - 1].set(TREE).at[r - 4, c].set(TREE)
    inv = state.inventory.replace(wood=3, stone=2, stone_pickaxe=1)
    ach = state.achievements.at[0].set(True).at[13].set(True)
    state = state.replace(map=grid, inventory=inv, achievements=ach, player_health=7, player_food=5)
    z, obs = _z(classic_env, classic_observe, state)
    assert (z["wood"], z["stone"], z["stone_pickaxe"], z["wood_pickaxe"]) == (3, 2, 1, 0)
    assert z["achievement:COLLECT_WOOD"] == 1 and z["achievement:MAKE_STONE_PICKAXE"] == 1
    assert z["achievement:PLACE_TABLE"] == 0
    assert (z["intrinsic:health"], z["intrinsic:food"]) == (7, 5)
    assert z["closest:CRAFTING_TABLE"] == 3
    assert z["closest:TREE"] == 1
    assert z["closest:FURNACE"] == UNSEEN_DISTANCE
    assert z["closest:GRASS"] == 0  # the player stands on grass
    # observation offsets: K=2 nearest trees, (drow/r, dcol/r, found) each
    env = classic_env
    k, radius = env.config.k_nearest, env.config.radius
    feats = obs[env.base_obs_dim :].reshape(-1, k, 3)
    np.testing.assert_allclose(feats[TREE, 0], [0, -1 / radius, 1])
    np.testing.assert_allclose(feats[TREE, 1], [-4 / radius, 0, 1])
    np.testing.assert_allclose(feats[TABLE, 1], [0, 0, 0])  # only one table
    assert obs.shape == (env.obs_dim,)


def test_craftax_hand_built_state(craftax_env, craftax_reset, craftax_observe):
    _, state = craftax_reset(jax.random.PRNGKey(1))
    r, c = (int(v) for v in state.player_position)
    level = 1
    items = state.item_map.at[level, r - 2, c].set(2)  # LADDER_DOWN two rows up
    inv = state.inventory.replace(pickaxe=2, armour=jnp.array([1, 0, 2, 0]), arrows=4)
    killed = state.monsters_killed.at[level].set(5)
    state = state.replace(
        player_level=level, item_map=items, inventory=inv, monsters_killed=killed, player_mana=6
    )
    z, _ = _z(craftax_env, craftax_observe, state)
    assert (z["pickaxe"], z["arrows"], z["armour_helmet"], z["armour_leggings"]) == (2, 4, 1, 2)
    assert z["level:player_level"] == 1
    assert z["level:monsters_killed_1"] == 5
    assert z["level:monsters_killed_0"] == int(state.monsters_killed[0])  # 10: overworld is clear
    assert z["intrinsic:mana"] == 6
    assert z["closest:LADDER_DOWN"] == 2
