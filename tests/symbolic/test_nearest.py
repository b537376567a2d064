"""Nearest-instance search against brute force."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.symbolic.nearest import (
    ball_offsets,
    nearest_of_types,
    nearest_points,
    window_cells,
)
from scalar.symbolic.registry import UNSEEN_OFFSET


def brute_nearest(grid, pos, types, radius, k, fill):
    """For each type, the k nearest cells in the L1 ball, ties by (drow, dcol)."""
    H, W = grid.shape
    out = np.full((types, k, 2), UNSEEN_OFFSET)
    for t in range(types):
        cells = []
        for dr in range(-radius, radius + 1):
            for dc in range(-radius, radius + 1):
                if abs(dr) + abs(dc) > radius:
                    continue
                r, c = pos[0] + dr, pos[1] + dc
                v = grid[r, c] if 0 <= r < H and 0 <= c < W else fill
                if v == t:
                    cells.append((abs(dr) + abs(dc), dr, dc))
        for j, (_, dr, dc) in enumerate(sorted(cells)[:k]):
            out[t, j] = (dr, dc)
    return out


def test_ball_is_sorted_and_complete():
    offs = ball_offsets(4)
    assert len(offs) == 2 * 4 * 4 + 2 * 4 + 1
    d = np.abs(offs).sum(1)
    assert (np.diff(d) >= 0).all() and tuple(offs[0]) == (0, 0)


@pytest.mark.parametrize("seed", range(4))
def test_nearest_of_types_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    grid = rng.integers(0, 6, size=(20, 20)) * (rng.random((20, 20)) < 0.3)
    pos = rng.integers(0, 20, size=2)
    radius, k, types = 6, 3, 7  # type 6 never occurs, type 1 is also the off-map fill
    fn = jax.jit(lambda g, p: nearest_of_types(window_cells(g, p, radius, 1), types, radius, k))
    offs, found = fn(jnp.asarray(grid), jnp.asarray(pos))
    ref = brute_nearest(grid, pos, types, radius, k, fill=1)
    np.testing.assert_array_equal(np.asarray(offs), ref)
    np.testing.assert_array_equal(np.asarray(found), (ref != UNSEEN_OFFSET).any(-1))
    assert not np.asarray(found)[6].any()


def test_nearest_points_masks_inactive_and_far():
    player = jnp.array([10, 10])
    pos = jnp.array([[10, 12], [11, 10], [30, 30], [9, 9]])
    mask = jnp.array([True, True, True, False])
    offs, found = nearest_points(player, pos, mask, radius=5, k=3)
    assert offs.tolist() == [[1, 0], [0, 2], [UNSEEN_OFFSET, UNSEEN_OFFSET]]
    assert found.tolist() == [True, True, False]
