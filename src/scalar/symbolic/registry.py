"""Named factors of the symbolic state z = phi(s), one registry per environment.

A factor is one scalar slot of the flat vector ``z``. Skill specs, rewards and
terminations refer to factors by name (``wood``, ``achievement:COLLECT_WOOD``,
``intrinsic:health``, ``level:player_level``, ``closest:TREE``); the registry turns
names into indices and rejects misspelt names with a suggestion.

This module is pure Python (no jax) so the host layer can import it cheaply.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from functools import cache

INVENTORY_CAP = 9
"""Craftax-Classic caps every countable inventory item at 9."""

CRAFTAX_INVENTORY_CAP = 99
"""Craftax (full) clips countable items at 99 (``clip_inventory_and_intrinsics``)."""

UNSEEN_OFFSET = 30
"""Offset (dx, dy) reported for a block type that is not within the search radius."""

UNSEEN_DISTANCE = 2 * UNSEEN_OFFSET
"""L1 distance that corresponds to the unseen offset (30, 30)."""

FACTOR_KINDS = ("inventory", "achievement", "intrinsic", "level", "attribute", "closest")


class UnknownFactorError(KeyError):
    """A factor name that the environment's registry does not know."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


@dataclass(frozen=True)
class Factor:
    """One named scalar slot of z."""

    name: str
    """Stable name, e.g. ``wood`` or ``achievement:COLLECT_WOOD``."""
    kind: str
    """One of FACTOR_KINDS."""
    index: int
    """Position in the flat z vector."""
    binary: bool = False
    """True for tools and achievements (values 0 or 1)."""
    cap: int | None = None
    """Largest value the game allows (9 for countable items), None if unbounded."""


CLASSIC_INVENTORY = (
    "wood",
    "stone",
    "coal",
    "iron",
    "diamond",
    "sapling",
    "wood_pickaxe",
    "stone_pickaxe",
    "iron_pickaxe",
    "wood_sword",
    "stone_sword",
    "iron_sword",
)
CLASSIC_TOOLS = frozenset(CLASSIC_INVENTORY[6:])

CLASSIC_BLOCKS = (
    "INVALID",
    "OUT_OF_BOUNDS",
    "GRASS",
    "WATER",
    "STONE",
    "TREE",
    "WOOD",
    "PATH",
    "COAL",
    "IRON",
    "DIAMOND",
    "CRAFTING_TABLE",
    "FURNACE",
    "SAND",
    "LAVA",
    "PLANT",
    "RIPE_PLANT",
)
CLASSIC_MOBS = ("zombie", "cow", "skeleton", "arrow")

CLASSIC_ACHIEVEMENTS = (
    "COLLECT_WOOD",
    "PLACE_TABLE",
    "EAT_COW",
    "COLLECT_SAPLING",
    "COLLECT_DRINK",
    "MAKE_WOOD_PICKAXE",
    "MAKE_WOOD_SWORD",
    "PLACE_PLANT",
    "DEFEAT_ZOMBIE",
    "COLLECT_STONE",
    "PLACE_STONE",
    "EAT_PLANT",
    "DEFEAT_SKELETON",
    "MAKE_STONE_PICKAXE",
    "MAKE_STONE_SWORD",
    "WAKE_UP",
    "PLACE_FURNACE",
    "COLLECT_COAL",
    "COLLECT_IRON",
    "COLLECT_DIAMOND",
    "MAKE_IRON_PICKAXE",
    "MAKE_IRON_SWORD",
)

CRAFTAX_INVENTORY = (
    "wood",
    "stone",
    "coal",
    "iron",
    "diamond",
    "sapling",
    "pickaxe",
    "sword",
    "bow",
    "arrows",
    "armour_helmet",
    "armour_chestplate",
    "armour_leggings",
    "armour_boots",
    "torches",
    "ruby",
    "sapphire",
    "potion_red",
    "potion_green",
    "potion_blue",
    "potion_pink",
    "potion_cyan",
    "potion_yellow",
    "books",
)
# pickaxe and sword are tiers (0 none, 1 wood, 2 stone, 3 iron, 4 diamond); armour pieces are
# tiers (0 none, 1 iron, 2 diamond); the bow is binary.
CRAFTAX_TIERED = {
    "pickaxe": 4,
    "sword": 4,
    "armour_helmet": 2,
    "armour_chestplate": 2,
    "armour_leggings": 2,
    "armour_boots": 2,
    "bow": 1,
}

CRAFTAX_BLOCKS = CLASSIC_BLOCKS + (
    "WALL",
    "DARKNESS",
    "WALL_MOSS",
    "STALAGMITE",
    "SAPPHIRE",
    "RUBY",
    "CHEST",
    "FOUNTAIN",
    "FIRE_GRASS",
    "ICE_GRASS",
    "GRAVEL",
    "FIRE_TREE",
    "ICE_SHRUB",
    "ENCHANTMENT_TABLE_FIRE",
    "ENCHANTMENT_TABLE_ICE",
    "NECROMANCER",
    "GRAVE",
    "GRAVE2",
    "GRAVE3",
    "NECROMANCER_VULNERABLE",
)
CRAFTAX_ITEMS = ("TORCH", "LADDER_DOWN", "LADDER_UP", "LADDER_DOWN_BLOCKED")
"""Item-map types (index 1..4 of craftax's ItemType) tracked like blocks."""
CRAFTAX_MOBS = ("melee", "passive", "ranged", "mob_projectile")

CRAFTAX_NUM_LEVELS = 9
CRAFTAX_ATTRIBUTES = ("xp", "dexterity", "strength", "intelligence")


@dataclass(frozen=True)
class FactorRegistry:
    """Every named factor of one environment, in z order."""

    env_name: str
    """CLI name of the environment: ``classic`` or ``craftax``."""
    factors: tuple[Factor, ...]
    block_types: tuple[str, ...]
    """Types tracked by closest-offsets (blocks, then items for Craftax)."""
    mob_types: tuple[str, ...]
    achievements: tuple[str, ...]
    """Achievement names in z order."""
    achievement_ids: tuple[int, ...]
    """Index of each achievement in the game's achievement array."""
    inventory: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.factors)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.factors)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name()

    def __getitem__(self, name: str) -> Factor:
        try:
            return self._by_name()[name]
        except KeyError:
            raise UnknownFactorError(self._unknown_message(name)) from None

    def index(self, name: str) -> int:
        return self[name].index

    def of_kind(self, kind: str) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors if f.kind == kind)

    def indices(self, kind: str) -> list[int]:
        return [f.index for f in self.of_kind(kind)]

    def _by_name(self) -> dict[str, Factor]:
        return _name_index(self)

    def _unknown_message(self, name: str) -> str:
        close = difflib.get_close_matches(str(name), self.names, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        return f"unknown factor {name!r} for env {self.env_name!r}{hint}"


@cache
def _name_index(registry: FactorRegistry) -> dict[str, Factor]:
    return {f.name: f for f in registry.factors}


class _Builder:
    def __init__(self) -> None:
        self.factors: list[Factor] = []

    def add(self, name: str, kind: str, binary: bool = False, cap: int | None = None) -> None:
        self.factors.append(Factor(name, kind, len(self.factors), binary, cap))


def _classic() -> FactorRegistry:
    b = _Builder()
    for item in CLASSIC_INVENTORY:
        tool = item in CLASSIC_TOOLS
        b.add(item, "inventory", binary=tool, cap=1 if tool else INVENTORY_CAP)
    for ach in CLASSIC_ACHIEVEMENTS:
        b.add(f"achievement:{ach}", "achievement", binary=True, cap=1)
    for name in ("health", "food", "drink", "energy"):
        b.add(f"intrinsic:{name}", "intrinsic", cap=9)
    for block in CLASSIC_BLOCKS:
        b.add(f"closest:{block}", "closest")
    return FactorRegistry(
        "classic",
        tuple(b.factors),
        CLASSIC_BLOCKS,
        CLASSIC_MOBS,
        CLASSIC_ACHIEVEMENTS,
        tuple(range(len(CLASSIC_ACHIEVEMENTS))),
        CLASSIC_INVENTORY,
    )


def _craftax(achievements: tuple[tuple[str, int], ...]) -> FactorRegistry:
    b = _Builder()
    for item in CRAFTAX_INVENTORY:
        tier = CRAFTAX_TIERED.get(item)
        b.add(item, "inventory", binary=tier == 1, cap=tier if tier else CRAFTAX_INVENTORY_CAP)
    for ach, _ in achievements:
        b.add(f"achievement:{ach}", "achievement", binary=True, cap=1)
    for name in ("health", "food", "drink", "energy", "mana"):
        b.add(f"intrinsic:{name}", "intrinsic")
    b.add("level:player_level", "level", cap=CRAFTAX_NUM_LEVELS - 1)
    for level in range(CRAFTAX_NUM_LEVELS):
        b.add(f"level:monsters_killed_{level}", "level")
    for attr in CRAFTAX_ATTRIBUTES:
        b.add(f"attribute:{attr}", "attribute")
    types = CRAFTAX_BLOCKS + CRAFTAX_ITEMS
    for block in types:
        b.add(f"closest:{block}", "closest")
    return FactorRegistry(
        "craftax",
        tuple(b.factors),
        types,
        CRAFTAX_MOBS,
        tuple(a for a, _ in achievements),
        tuple(i for _, i in achievements),
        CRAFTAX_INVENTORY,
    )


def craftax_achievements() -> tuple[tuple[str, int], ...]:
    """The real Craftax achievement enum as (name, index), in index order.

    Read from craftax's constants so the registry can never drift from the game.
    """
    from craftax.craftax.constants import Achievement

    return tuple((a.name, a.value) for a in sorted(Achievement, key=lambda a: a.value))


ENV_NAMES = ("classic", "craftax")


@cache
def get_registry(env_name: str) -> FactorRegistry:
    """The factor registry of ``classic`` or ``craftax``."""
    if env_name == "classic":
        return _classic()
    if env_name == "craftax":
        return _craftax(craftax_achievements())
    raise ValueError(f"unknown env {env_name!r}; choose one of {', '.join(ENV_NAMES)}")
