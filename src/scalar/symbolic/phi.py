"""phi(s) -> z: the symbolic abstraction of one Craftax state (jittable, unbatched).

z is a flat float32 vector laid out by the env's FactorRegistry. Per-step
differences are plain ``z_next - z_prev``; for ``closest:`` factors a negative
difference means the player got closer.
"""

from __future__ import annotations

import jax.numpy as jnp

from scalar.symbolic.nearest import l1_distance
from scalar.symbolic.registry import CLASSIC_INVENTORY, FactorRegistry


def _f32(values) -> jnp.ndarray:
    return jnp.asarray(values, dtype=jnp.float32).reshape(-1)


def closest_distances(block_offsets: jnp.ndarray) -> jnp.ndarray:
    """(T,) L1 distance to the nearest instance of each type, from (T, K, 2) offsets."""
    return l1_distance(block_offsets[:, 0, :]).astype(jnp.float32)


def phi_classic(state, block_offsets: jnp.ndarray, registry: FactorRegistry) -> jnp.ndarray:
    """z for a Craftax-Classic EnvState; ``block_offsets`` is (T, K, 2) from nearest_of_types."""
    inv = state.inventory
    parts = [
        _f32([getattr(inv, name) for name in CLASSIC_INVENTORY]),
        _f32(state.achievements[jnp.asarray(registry.achievement_ids)]),
        _f32([state.player_health, state.player_food, state.player_drink, state.player_energy]),
        closest_distances(block_offsets),
    ]
    return jnp.concatenate(parts)


def phi_craftax(state, block_offsets: jnp.ndarray, registry: FactorRegistry) -> jnp.ndarray:
    """z for a Craftax EnvState; ``block_offsets`` covers blocks then item types."""
    inv = state.inventory
    parts = [
        _f32([inv.wood, inv.stone, inv.coal, inv.iron, inv.diamond, inv.sapling]),
        _f32([inv.pickaxe, inv.sword, inv.bow, inv.arrows]),
        _f32(inv.armour),
        _f32([inv.torches, inv.ruby, inv.sapphire]),
        _f32(inv.potions),
        _f32([inv.books]),
        _f32(state.achievements[jnp.asarray(registry.achievement_ids)]),
        _f32(
            [
                state.player_health,
                state.player_food,
                state.player_drink,
                state.player_energy,
                state.player_mana,
            ]
        ),
        _f32([state.player_level]),
        _f32(state.monsters_killed),
        _f32(
            [
                state.player_xp,
                state.player_dexterity,
                state.player_strength,
                state.player_intelligence,
            ]
        ),
        closest_distances(block_offsets),
    ]
    return jnp.concatenate(parts)
