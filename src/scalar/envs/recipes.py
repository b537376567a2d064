"""Changed crafting and placing recipes, applied around Craftax's own step (paper Table 2).

A recipe says, for one crafting or placing action, the least of each inventory item the
action requires and how much of each it consumes. ``GAME_RECIPES`` are Craftax's own
(craftax 1.6.1's ``game_logic.py``; ``tests/envs/test_recipes.py`` checks every entry
against the game). A ``Recipes`` set names the actions whose recipe differs.

Nothing in the installed ``craftax`` package is edited or patched. For a changed action,
``RecipeTable`` works on the step's input and output only:

- before the step, the action becomes NOOP when the inventory lacks the new
  requirement (in Craftax a crafting or placing action that fails does nothing else);
- after the step, when the action succeeded (an item it consumes in the game went
  down), the game's consumption is given back and the new one taken.

So a changed requirement may only be stricter than the game's, item by item: the game
checks its own amounts, which the new ones then imply. The table's other conditions
(a nearby table or furnace, a free cell to place on, a tool level) stay the game's.
Unchanged actions step exactly as Craftax does.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np


class RecipeError(ValueError):
    """A recipe variant or table that cannot be applied; the message is one line."""


def _r(requires: dict, consumes: dict | None = None) -> tuple[dict, dict]:
    return requires, dict(requires if consumes is None else consumes)


_CLASSIC_TOOLS = {
    "MAKE_WOOD_PICKAXE": _r({"wood": 1}),
    "MAKE_STONE_PICKAXE": _r({"wood": 1, "stone": 1}),
    "MAKE_IRON_PICKAXE": _r({"wood": 1, "stone": 1, "iron": 1, "coal": 1}),
    "MAKE_WOOD_SWORD": _r({"wood": 1}),
    "MAKE_STONE_SWORD": _r({"wood": 1, "stone": 1}),
    "MAKE_IRON_SWORD": _r({"wood": 1, "stone": 1, "iron": 1, "coal": 1}),
}
_PLACING = {
    "PLACE_TABLE": _r({"wood": 2}),
    "PLACE_FURNACE": _r({"stone": 1}),
    "PLACE_STONE": _r({"stone": 1}),
    "PLACE_PLANT": _r({"sapling": 1}),
}

GAME_RECIPES: dict[str, dict[str, tuple[dict, dict]]] = {
    "classic": {**_PLACING, **_CLASSIC_TOOLS},
    "craftax": {
        **_PLACING,
        "PLACE_TORCH": _r({"torches": 1}),
        **_CLASSIC_TOOLS,
        "MAKE_DIAMOND_PICKAXE": _r({"wood": 1, "diamond": 3}),
        "MAKE_DIAMOND_SWORD": _r({"wood": 1, "diamond": 2}),
        "MAKE_IRON_ARMOUR": _r({"iron": 3, "coal": 3}),
        "MAKE_DIAMOND_ARMOUR": _r({"diamond": 3}),
        "MAKE_ARROW": _r({"wood": 1, "stone": 1}),
        "MAKE_TORCH": _r({"wood": 1, "coal": 1}),
    },
}
"""(requires, consumes) per crafting or placing action: the game's own amounts."""

ITEMS = {
    "classic": (
        "wood", "stone", "coal", "iron", "diamond", "sapling",
        "wood_pickaxe", "stone_pickaxe", "iron_pickaxe",
        "wood_sword", "stone_sword", "iron_sword",
    ),
    "craftax": (
        "wood", "stone", "coal", "iron", "diamond", "sapling", "pickaxe", "sword",
        "bow", "arrows", "torches", "ruby", "sapphire", "books",
    ),
}  # fmt: skip
"""The scalar inventory fields a recipe may name (Craftax's ``Inventory``)."""

INVENTORY_CAP = {"classic": 9, "craftax": 99}
"""The most of one item the game's inventory holds (its ``cap_inventory``)."""


def _changed(env: str, action: str, item: str, amount: int) -> dict:
    requires, consumes = GAME_RECIPES[env][action]
    return {
        action: {"requires": {**requires, item: amount}, "consumes": {**consumes, item: amount}}
    }


VARIANTS = ("table_3_wood", "iron_pickaxe_2_iron", "iron_pickaxe_2_wood", "iron_sword_3_iron")
"""The paper's Table 2 rows: each changes one recipe, requirement and cost alike."""

_VARIANT_CHANGES = {
    "table_3_wood": ("PLACE_TABLE", "wood", 3),
    "iron_pickaxe_2_iron": ("MAKE_IRON_PICKAXE", "iron", 2),
    "iron_pickaxe_2_wood": ("MAKE_IRON_PICKAXE", "wood", 2),
    "iron_sword_3_iron": ("MAKE_IRON_SWORD", "iron", 3),
}


@dataclass(frozen=True)
class Recipe:
    """One action's recipe: (item, least held) and (item, consumed), sorted by item."""

    action: str
    requires: tuple[tuple[str, int], ...]
    consumes: tuple[tuple[str, int], ...]

    def to_dict(self) -> dict:
        return {"requires": dict(self.requires), "consumes": dict(self.consumes)}


@dataclass(frozen=True)
class Recipes:
    """The recipes of a run that differ from the game's; hashable (part of EnvConfig)."""

    name: str
    changes: tuple[Recipe, ...]

    def to_dict(self) -> dict:
        return {"name": self.name, "recipes": {r.action: r.to_dict() for r in self.changes}}

    def changed(self, action: str) -> Recipe | None:
        return next((r for r in self.changes if r.action == action), None)

    def requirement(self, env: str, action: str, item: str) -> int:
        """The amount of ``item`` that ``action`` requires under these recipes."""
        recipe = self.changed(action)
        if recipe is None:
            return GAME_RECIPES[env][action][0].get(item, 0)
        return dict(recipe.requires).get(item, 0)


def _amount(where: str, value: Any, cap: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RecipeError(f"{where}: expected a whole number, got {value!r}")
    if not 0 <= value <= cap:
        raise RecipeError(f"{where}: {value} is outside 0..{cap} (the game's inventory cap)")
    return value


def _amounts(where: str, value: Any, env: str) -> dict[str, int]:
    if not isinstance(value, Mapping):
        raise RecipeError(f"{where}: expected an object of item: amount")
    out = {}
    for item, amount in value.items():
        if item not in ITEMS[env]:
            raise RecipeError(
                f"{where}.{item}: not an inventory item of {env} ({', '.join(ITEMS[env])})"
            )
        out[item] = _amount(f"{where}.{item}", amount, INVENTORY_CAP[env])
    return out


def recipes_from_dict(data: Any, env: str, name: str | None = None) -> Recipes:
    """Validate ``{"name"?, "env"?, "recipes": {ACTION: {"requires", "consumes"}}}``.

    Actions left out keep the game's recipe. Every problem is a one-line RecipeError
    that names the field."""
    if env not in GAME_RECIPES:
        raise RecipeError(f"unknown env {env!r}")
    if not isinstance(data, Mapping):
        raise RecipeError("a recipe table is a JSON object with a 'recipes' object")
    unknown = sorted(set(data) - {"name", "env", "recipes"})
    if unknown:
        raise RecipeError(f"unknown field {unknown[0]!r} (expected name, env, recipes)")
    if data.get("env", env) != env:
        raise RecipeError(f"env: these recipes are for {data['env']!r}, not {env!r}")
    name = data.get("name", name or "custom")
    if not isinstance(name, str) or not name:
        raise RecipeError("name: expected a non-empty string")
    table = data.get("recipes")
    if not isinstance(table, Mapping) or not table:
        raise RecipeError("recipes: expected a non-empty object of ACTION: recipe")
    game = GAME_RECIPES[env]
    changes = []
    for action, entry in table.items():
        where = f"recipes.{action}"
        if action not in game:
            raise RecipeError(
                f"{where}: not a crafting or placing action of {env} ({', '.join(game)})"
            )
        if not isinstance(entry, Mapping):
            raise RecipeError(f"{where}: expected an object with requires and consumes")
        extra = sorted(set(entry) - {"requires", "consumes"})
        if extra:
            raise RecipeError(f"{where}: unknown field {extra[0]!r}")
        for key in ("requires", "consumes"):
            if key not in entry:
                raise RecipeError(f"{where}: missing {key!r}")
        requires = _amounts(f"{where}.requires", entry["requires"], env)
        consumes = _amounts(f"{where}.consumes", entry["consumes"], env)
        old_requires, _ = game[action]
        for item, least in old_requires.items():
            if requires.get(item, 0) < least:
                raise RecipeError(
                    f"{where}.requires.{item}: {requires.get(item, 0)} is below the game's "
                    f"{least}; a changed recipe may only require more (Craftax checks its own)"
                )
        for item, used in consumes.items():
            if used > requires.get(item, 0):
                raise RecipeError(
                    f"{where}.consumes.{item}: {used} is more than it requires "
                    f"({requires.get(item, 0)}); the inventory would go negative"
                )
        recipe = Recipe(action, tuple(sorted(requires.items())), tuple(sorted(consumes.items())))
        if not _is_game_recipe(env, recipe):  # an entry equal to the game's changes nothing
            changes.append(recipe)
    return Recipes(name, tuple(sorted(changes, key=lambda r: r.action)))


def _is_game_recipe(env: str, recipe: Recipe) -> bool:
    requires, consumes = GAME_RECIPES[env][recipe.action]
    return _nonzero(dict(recipe.requires)) == requires and _nonzero(dict(recipe.consumes)) == (
        consumes
    )


def _nonzero(amounts: dict) -> dict:
    return {k: v for k, v in amounts.items() if v}


def variant(name: str, env: str) -> Recipes:
    """One of the paper's named variants (``VARIANTS``)."""
    if name not in _VARIANT_CHANGES:
        raise RecipeError(f"unknown recipe variant {name!r}; choose one of {', '.join(VARIANTS)}")
    action, item, amount = _VARIANT_CHANGES[name]
    return recipes_from_dict({"recipes": _changed(env, action, item, amount)}, env, name)


MAX_RECIPE_FILE = 1 << 20


def load_recipes(spec: str, env: str) -> Recipes | None:
    """``--recipes``: a variant name, a JSON file, or ``none``/empty (the game's)."""
    if spec in ("", "none", "game"):
        return None
    if spec in _VARIANT_CHANGES:
        return variant(spec, env)
    path = Path(spec)
    if not path.suffix == ".json":
        raise RecipeError(
            f"--recipes {spec}: not a variant ({', '.join(VARIANTS)}) or a .json recipe table"
        )
    if not path.is_file():
        raise RecipeError(f"--recipes {spec}: no such file")
    if path.stat().st_size > MAX_RECIPE_FILE:
        raise RecipeError(f"--recipes {spec}: larger than {MAX_RECIPE_FILE} bytes")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise RecipeError(f"--recipes {spec}: not valid UTF-8 JSON ({err})") from None
    try:
        return recipes_from_dict(data, env, path.stem)
    except RecipeError as err:
        raise RecipeError(f"--recipes {spec}: {err}") from None


class RecipeTable:
    """The arrays a changed step reads: per action id, new and game amounts per item."""

    def __init__(self, recipes: Recipes, env: str, action_ids: Mapping[str, int], num_actions):
        items = ITEMS[env]
        self.items = items
        shape = (num_actions, len(items))
        changed = np.zeros(num_actions, bool)
        requires, consumes, game_consumes = (np.zeros(shape, np.int32) for _ in range(3))
        for recipe in recipes.changes:
            a = action_ids[recipe.action]
            changed[a] = True
            for item, n in recipe.requires:
                requires[a, items.index(item)] = n
            for item, n in recipe.consumes:
                consumes[a, items.index(item)] = n
            for item, n in GAME_RECIPES[env][recipe.action][1].items():
                game_consumes[a, items.index(item)] = n
        self.changed = jnp.asarray(changed)
        self.requires = jnp.asarray(requires)
        self.consumes = jnp.asarray(consumes)
        self.game_consumes = jnp.asarray(game_consumes)

    def inventory(self, state) -> jnp.ndarray:
        return jnp.stack([getattr(state.inventory, i) for i in self.items]).astype(jnp.int32)

    def with_inventory(self, state, inv: jnp.ndarray):
        old = state.inventory
        fields = {
            i: inv[k].astype(jnp.asarray(getattr(old, i)).dtype) for k, i in enumerate(self.items)
        }
        return state.replace(inventory=old.replace(**fields))

    def before(self, state, action, noop: int):
        """(action to step with, inventory before): NOOP where the new requirement fails."""
        inv = self.inventory(state)
        unmet = self.changed[action] & ~jnp.all(inv >= self.requires[action])
        return jnp.where(unmet, noop, action), inv

    def after(self, state, action, inv_before: jnp.ndarray):
        """The stepped state with the new consumption in place of the game's."""
        inv = self.inventory(state)
        used = self.game_consumes[action] > 0
        succeeded = self.changed[action] & jnp.any(used & (inv < inv_before))
        fix = jnp.where(succeeded, self.game_consumes[action] - self.consumes[action], 0)
        return self.with_inventory(state, inv + fix)
