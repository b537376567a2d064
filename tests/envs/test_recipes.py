"""Changed recipes around Craftax's step, checked on real states against the game."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.envs.recipes import (
    GAME_RECIPES,
    ITEMS,
    VARIANTS,
    RecipeError,
    load_recipes,
    recipes_from_dict,
    variant,
)

ENVS = ("classic", "craftax")


def _constants(env: str):
    if env == "classic":
        from craftax.craftax_classic import constants
    else:
        from craftax.craftax import constants
    return constants


@pytest.fixture(scope="module")
def plain():
    return {name: CraftaxEnv(EnvConfig(name=name)) for name in ENVS}


@pytest.fixture(scope="module")
def steps():
    """One jitted step per env config, shared by the tests (each compiles once)."""
    cache = {}

    def get(env: CraftaxEnv):
        if env.config not in cache:
            cache[env.config] = jax.jit(env.step)
        return cache[env.config]

    return get


_RESETS: dict = {}


def _reset(env: CraftaxEnv):
    if env.name not in _RESETS:
        _RESETS[env.name] = jax.jit(env.reset)
    return _RESETS[env.name]


def workshop(env: CraftaxEnv, inventory: dict, seed: int = 0):
    """A real reset state with a table and a furnace beside the player, facing grass,
    no mob near, holding exactly ``inventory`` (every other item 0)."""
    c = _constants(env.name)
    _, state = _reset(env)(jax.random.PRNGKey(seed))  # arrays throughout, as in training
    pos = np.asarray(state.player_position)
    cells = {
        (0, 1): c.BlockType.CRAFTING_TABLE.value,
        (1, 0): c.BlockType.FURNACE.value,
        (-1, 0): c.BlockType.GRASS.value,  # the cell faced (direction 3 is [-1, 0])
        (0, -1): c.BlockType.GRASS.value,
    }
    grid = state.map if env.classic else state.map[state.player_level]
    for (dx, dy), block in cells.items():
        grid = grid.at[pos[0] + dx, pos[1] + dy].set(block)
    mobs = jnp.zeros_like(state.mob_map)
    if env.classic:
        state = state.replace(map=grid, mob_map=mobs)
    else:
        state = state.replace(map=state.map.at[state.player_level].set(grid), mob_map=mobs)
    dtype = {i: jnp.asarray(getattr(state.inventory, i)).dtype for i in ITEMS[env.name]}
    zero = {i: jnp.zeros((), d) for i, d in dtype.items()}
    held = {i: jnp.asarray(n, dtype[i]) for i, n in inventory.items()}
    return state.replace(
        player_direction=jnp.asarray(3, state.player_direction.dtype),
        inventory=state.inventory.replace(**(zero | held)),
    )


def held(state, env: str) -> dict:
    return {i: int(getattr(state.inventory, i)) for i in ITEMS[env]}


def action_id(env: str, action: str) -> int:
    return _constants(env).Action[action].value


def trees_equal(a, b) -> bool:
    leaves = jax.tree.leaves(jax.tree.map(lambda x, y: jnp.array_equal(x, y), a, b))
    return all(bool(x) for x in leaves)


KEY = jax.random.PRNGKey(7)


@pytest.mark.parametrize("env_name", ENVS)
def test_the_game_table_is_the_games_own_amounts(env_name, plain, steps):
    """Every GAME_RECIPES entry against Craftax itself: the exact requirement succeeds and
    consumes exactly the listed amounts; one less of any required item fails, and a
    failed crafting or placing action steps exactly like NOOP (what RecipeTable uses)."""
    env = plain[env_name]
    step = steps(env)
    noop = action_id(env_name, "NOOP")
    for action, (requires, consumes) in GAME_RECIPES[env_name].items():
        a = action_id(env_name, action)
        state = workshop(env, requires)
        _, after, _, _ = step(KEY, state, a)
        got = held(after, env_name)
        for item in requires:
            want = requires[item] - consumes.get(item, 0)
            assert got[item] == want, (action, item, got[item], want)
        for item, least in requires.items():
            short = workshop(env, requires | {item: least - 1})
            obs, failed, reward, _ = step(KEY, short, a)
            obs_n, idle, reward_n, _ = step(KEY, short, noop)
            assert held(failed, env_name) == held(short, env_name), (action, item)
            assert trees_equal(failed, idle), (action, item)
            assert jnp.array_equal(obs, obs_n) and float(reward) == float(reward_n)


@pytest.mark.parametrize("env_name", ENVS)
@pytest.mark.parametrize("name", VARIANTS)
def test_each_variant_fails_with_the_old_amounts_and_consumes_the_new(env_name, name, plain, steps):
    recipes = variant(name, env_name)
    (recipe,) = recipes.changes
    env = CraftaxEnv(EnvConfig(name=env_name, recipes=recipes))
    step, step_plain = steps(env), steps(plain[env_name])
    a = action_id(env_name, recipe.action)
    old, _ = GAME_RECIPES[env_name][recipe.action]
    new_requires, new_consumes = dict(recipe.requires), dict(recipe.consumes)
    ach = _constants(env_name).Achievement[recipe.action]

    # the game's amounts: enough for Craftax, not for the variant
    state = workshop(env, old)
    obs, after, reward, done = step(KEY, state, a)
    obs_n, idle, reward_n, done_n = step_plain(KEY, state, action_id(env_name, "NOOP"))
    assert held(after, env_name) == held(state, env_name)
    assert not bool(after.achievements[ach.value])
    assert trees_equal(after, idle) and jnp.array_equal(obs, obs_n)
    assert float(reward) == float(reward_n) and bool(done) == bool(done_n)

    # the new amounts: succeeds, consumes the new amounts, and otherwise is the game's step
    state = workshop(env, new_requires)
    obs, after, reward, done = step(KEY, state, a)
    obs_g, game, reward_g, done_g = step_plain(KEY, state, a)
    assert bool(after.achievements[ach.value])
    got, game_held = held(after, env_name), held(game, env_name)
    for item in new_requires:  # the crafted item goes up, as in the game
        want = new_requires[item] - new_consumes.get(item, 0)
        assert got[item] == want, (item, got[item], want)
    assert trees_equal(after.replace(inventory=game.inventory), game)
    assert game_held != got  # the game itself would have consumed less
    assert jnp.array_equal(obs, jax.jit(env._env.get_obs)(after))  # from the fixed state
    assert float(reward) == float(reward_g) and bool(done) == bool(done_g)


@pytest.mark.parametrize("env_name", ENVS)
def test_unchanged_actions_step_exactly_as_craftax(env_name, plain, steps):
    """A 96-step rollout of random actions, the changed one left out, from a stocked
    workshop: every state, observation, reward and done equals the plain game's."""
    recipes = variant("table_3_wood", env_name)
    env = CraftaxEnv(EnvConfig(name=env_name, recipes=recipes))
    step, step_plain = steps(env), steps(plain[env_name])
    stock = dict.fromkeys(("wood", "stone", "coal", "iron", "sapling"), 5)
    state = game = workshop(env, stock, seed=3)
    rng = np.random.default_rng(0)
    table = action_id(env_name, "PLACE_TABLE")
    crafting = [action_id(env_name, a) for a in GAME_RECIPES[env_name] if a != "PLACE_TABLE"]
    for t in range(96):
        a = int(rng.choice(crafting)) if t % 2 else int(rng.integers(env.num_actions))
        a = a if a != table else 0
        key = jax.random.PRNGKey(t)
        obs, state, reward, done = step(key, state, a)
        obs_g, game, reward_g, done_g = step_plain(key, game, a)
        assert trees_equal(state, game), t
        assert jnp.array_equal(obs, obs_g) and float(reward) == float(reward_g)
        assert bool(done) == bool(done_g)


def test_changed_recipes_run_batched_in_jit(steps):
    recipes = variant("table_3_wood", "classic")
    env = CraftaxEnv(EnvConfig(recipes=recipes))
    states = [workshop(env, {"wood": n}) for n in (2, 3, 5)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *states)
    a = jnp.full((3,), action_id("classic", "PLACE_TABLE"))
    keys = jax.random.split(KEY, 3)
    _, after, _, _ = jax.jit(jax.vmap(env.step))(keys, batch, a)
    assert after.inventory.wood.tolist() == [2, 0, 2]  # 2 is short; 3 and 5 pay 3


def test_config_round_trip_and_hash():
    cfg = EnvConfig(recipes=variant("iron_pickaxe_2_iron", "classic"))
    again = EnvConfig(**json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and hash(again) == hash(cfg)
    assert EnvConfig(**EnvConfig().to_dict()) == EnvConfig()
    assert cfg.changed_recipes and not EnvConfig().changed_recipes


def test_a_recipe_file_is_validated_one_line_per_problem(tmp_path):
    good = tmp_path / "table4.json"
    table = {"PLACE_TABLE": {"requires": {"wood": 4}, "consumes": {"wood": 3}}}
    good.write_text(json.dumps({"env": "classic", "recipes": table}))
    recipes = load_recipes(str(good), "classic")
    assert recipes.name == "table4" and recipes.requirement("classic", "PLACE_TABLE", "wood") == 4
    assert load_recipes("none", "classic") is None
    cases = {
        '{"recipes": {"PLACE_TABLE": {"requires": {"wood": 1}, "consumes": {"wood": 1}}}}': (
            "below the game's 2"
        ),
        '{"recipes": {"PLACE_TABLE": {"requires": {"wood": 3}, "consumes": {"wood": 4}}}}': (
            "more than it requires"
        ),
        '{"recipes": {"FLY": {"requires": {}, "consumes": {}}}}': "not a crafting or placing",
        '{"recipes": {"PLACE_TABLE": {"requires": {"gold": 3}, "consumes": {}}}}': "gold",
        '{"recipes": {"PLACE_TABLE": {"requires": {"wood": 10}, "consumes": {}}}}': "0..9",
        '{"recipes": {"PLACE_TABLE": {"requires": {"wood": 2.5}, "consumes": {}}}}': "whole",
        '{"recipes": {"PLACE_TABLE": {"requires": {"wood": 3}}}}': "missing 'consumes'",
        '{"env": "craftax", "recipes": {}}': "not 'classic'",
        '{"recipes": {}}': "non-empty",
        "[1, 2]": "JSON object",
        "{": "not valid UTF-8 JSON",
    }
    for text, expected in cases.items():
        path = tmp_path / "bad.json"
        path.write_text(text)
        with pytest.raises(RecipeError, match=None) as err:
            load_recipes(str(path), "classic")
        message = str(err.value)
        assert expected in message and "\n" not in message, (text, message)
    with pytest.raises(RecipeError, match="no such file"):
        load_recipes(str(tmp_path / "absent.json"), "classic")
    with pytest.raises(RecipeError, match="not a variant"):
        load_recipes("table_9_wood", "classic")


def test_an_entry_equal_to_the_games_changes_nothing():
    same = {"recipes": {"PLACE_TABLE": {"requires": {"wood": 2}, "consumes": {"wood": 2}}}}
    assert recipes_from_dict(same, "classic").changes == ()
    assert not EnvConfig(recipes=recipes_from_dict(same, "classic")).changed_recipes
