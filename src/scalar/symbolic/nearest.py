"""Nearest instances of each block and mob type around the player (jittable).

The search area is the L1 ball of a fixed radius around the player. Its cells are
listed once, at trace time, in order of increasing distance, so "the K nearest
cells of type t" is "the K lowest cell ids of that type": K segment-min passes over the W cells,
O(W * K) whatever the number of types. No sort, top-k or cumulative sum runs per
step (XLA's CPU cumsum is quadratic in the window).
"""

from __future__ import annotations

from functools import cache

import jax
import jax.numpy as jnp
import numpy as np

from scalar.symbolic.registry import UNSEEN_OFFSET


@cache
def ball_offsets(radius: int) -> np.ndarray:
    """(W, 2) int32 offsets (drow, dcol) with |drow|+|dcol| <= radius, nearest first.

    Ties are broken by row then column so the order is deterministic.
    """
    offs = [
        (dr, dc)
        for dr in range(-radius, radius + 1)
        for dc in range(-radius, radius + 1)
        if abs(dr) + abs(dc) <= radius
    ]
    offs.sort(key=lambda o: (abs(o[0]) + abs(o[1]), o[0], o[1]))
    return np.asarray(offs, dtype=np.int32)


def window_cells(grid: jnp.ndarray, position: jnp.ndarray, radius: int, fill: int) -> jnp.ndarray:
    """Values of ``grid`` (H, W) at the ball cells around ``position``; ``fill`` off-map."""
    offsets = jnp.asarray(ball_offsets(radius))
    cells = position[None, :] + offsets
    inside = (cells >= 0).all(-1) & (cells[:, 0] < grid.shape[0]) & (cells[:, 1] < grid.shape[1])
    clipped = jnp.clip(cells, 0, jnp.asarray(grid.shape) - 1)
    return jnp.where(inside, grid[clipped[:, 0], clipped[:, 1]], fill)


def nearest_of_types(
    cell_types: jnp.ndarray, num_types: int, radius: int, k: int
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """K nearest cells of every type in a ball listing.

    Args:
        cell_types: (W,) int, the type at each ball cell (from ``window_cells``).
        num_types: number of types T; type ids are 0..T-1.

    Returns:
        offsets: (T, K, 2) int32 (drow, dcol); ``UNSEEN_OFFSET`` for missing entries.
        found: (T, K) bool.
    """
    offsets = jnp.asarray(ball_offsets(radius))  # (W, 2)
    width = cell_types.shape[0]
    cell_ids = jnp.arange(width)
    taken = jnp.zeros((width,), bool)
    picks = []
    for _ in range(k):  # the lowest remaining cell id of a type is its nearest instance
        candidate = jnp.where(taken, width, cell_ids)
        pick = jax.ops.segment_min(candidate, cell_types, num_segments=num_types)  # (T,)
        picks.append(pick)
        taken = taken | (jnp.zeros((width + 1,), bool).at[pick].set(True)[:width])
    pick = jnp.stack(picks, -1)  # (T, K); == width where missing
    found = pick < width
    pick = jnp.minimum(pick, width - 1)
    out = jnp.where(found[..., None], offsets[pick], UNSEEN_OFFSET)
    return out.astype(jnp.int32), found


def nearest_points(
    player: jnp.ndarray, positions: jnp.ndarray, mask: jnp.ndarray, radius: int, k: int
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """K nearest active points (M, 2) within L1 ``radius`` of ``player``.

    Returns offsets (K, 2) int32 (``UNSEEN_OFFSET`` when missing) and found (K,) bool.
    """
    delta = positions - player[None, :]
    dist = jnp.abs(delta).sum(-1)
    ok = mask & (dist <= radius)
    big = jnp.iinfo(jnp.int32).max
    key = jnp.where(ok, dist, big)
    m = positions.shape[0]
    if m < k:  # pad so that we can always take k
        key = jnp.concatenate([key, jnp.full((k - m,), big, key.dtype)])
        delta = jnp.concatenate([delta, jnp.zeros((k - m, 2), delta.dtype)])
    order = jnp.argsort(key)[:k]
    found = key[order] < big
    out = jnp.where(found[:, None], delta[order], UNSEEN_OFFSET)
    return out.astype(jnp.int32), found


def offsets_to_features(offsets: jnp.ndarray, found: jnp.ndarray, radius: int) -> jnp.ndarray:
    """Flatten (..., K, 2) offsets into normalised (drow/r, dcol/r, found) features."""
    scaled = jnp.where(found[..., None], offsets / radius, 0.0)
    feats = jnp.concatenate([scaled, found[..., None].astype(jnp.float32)], axis=-1)
    return feats.reshape(-1).astype(jnp.float32)


def l1_distance(offsets: jnp.ndarray) -> jnp.ndarray:
    """L1 length of (..., 2) offsets; the unseen sentinel maps to 2 * UNSEEN_OFFSET."""
    return jnp.abs(offsets).sum(-1)
