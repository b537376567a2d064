"""The first layer over a Craftax observation, computed from its structure (exactly).

A symbolic Craftax observation starts with the local map: ``cells`` map cells of
``channels`` values each, in which the block type is one-hot (Craftax-Classic: exactly
one of 17 channels; Craftax: at most one of 37, all zero where the cell is dark). A
dense layer multiplies every one of those channels by its weight row. Where only one
channel of a group can be 1, ``obs @ kernel`` over that group is the kernel row of the
active channel: one row gathered per cell instead of ``size`` multiplied. The rest of
the observation (mob channels, which may hold several 1s, light, inventory, the
nearest-instance features) keeps the dense product. The sum is the same function as
``obs @ kernel``, with the same parameters; only the order of float additions differs.

On a 2-core CPU the gather loop over cells costs about as much as five dense input
columns, so a one-hot group of 17 (Classic) or 38 (Craftax) pays, and groups of fewer
than about 6 channels (Craftax's 5 item channels) are left dense.

What the encoder assumes of the observation is in :data:`LAYOUTS`;
``tests/rl/test_encoder.py`` checks it against real observations of both games, so a
Craftax release that changes the layout fails that test instead of silently computing
something else.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class ObsLayout:
    """Where the one-hot groups of the map part of an observation are."""

    name: str
    cells: int
    """Map cells at the start of the observation."""
    channels: int
    """Values per map cell (cell-major: cell 0's channels, then cell 1's, ...)."""
    groups: tuple[tuple[int, int], ...]
    """(first channel, size) of each group in which at most one channel is 1 and the
    others are 0 (all 0 allowed)."""
    base_dim: int
    """Length of Craftax's own observation (the map, then the rest); our features
    follow it."""

    @property
    def map_dim(self) -> int:
        return self.cells * self.channels

    @cached_property
    def dense_channels(self) -> tuple[tuple[int, int], ...]:
        """(start, stop) runs of channels per cell outside every group."""
        grouped = np.zeros(self.channels, bool)
        for first, size in self.groups:
            grouped[first : first + size] = True
        runs, start = [], None
        for c in range(self.channels + 1):
            inside = c < self.channels and not grouped[c]
            if inside and start is None:
                start = c
            if not inside and start is not None:
                runs.append((start, c))
                start = None
        return tuple(runs)

    def fits(self, obs_dim: int) -> bool:
        return obs_dim >= self.base_dim


LAYOUTS: dict[str, ObsLayout] = {
    # 7 x 9 cells; per cell 17 block types (one-hot), then 4 mob types (0/1 each)
    "classic": ObsLayout("classic", cells=63, channels=21, groups=((0, 17),), base_dim=1345),
    # 9 x 11 cells; per cell 37 block types and 5 item types (one-hot, zero when dark),
    # 40 mob channels (0/1 each) and the light bit. Items stay dense (see above).
    "craftax": ObsLayout("craftax", cells=99, channels=83, groups=((0, 37),), base_dim=8268),
}


def layout_problems(layout: ObsLayout, obs: np.ndarray, exactly_one: bool = False) -> list[str]:
    """What in observations ``obs`` (N, D) breaks ``layout``'s assumptions; empty when
    the structured product equals the dense one on them."""
    obs = np.asarray(obs, np.float32)
    if obs.ndim != 2 or obs.shape[1] < layout.base_dim:
        return [f"observations of shape {obs.shape}, expected (N, >= {layout.base_dim})"]
    problems = []
    x_map = obs[:, : layout.map_dim].reshape(len(obs), layout.cells, layout.channels)
    for first, size in layout.groups:
        group = x_map[..., first : first + size]
        if not np.isin(group, (0.0, 1.0)).all():
            problems.append(f"channels {first}..{first + size - 1} hold values other than 0/1")
        on = group.sum(-1)
        if (on > 1).any():
            problems.append(f"channels {first}..{first + size - 1}: a cell with {on.max():.0f} on")
        if exactly_one and (on != 1).any():
            problems.append(f"channels {first}..{first + size - 1}: a cell with none on")
    return problems


def layout_named(name: str | None) -> ObsLayout | None:
    """The layout of env ``name`` (None: a plain dense layer)."""
    if name is None:
        return None
    if name not in LAYOUTS:
        raise ValueError(f"no observation layout named {name!r}")
    return LAYOUTS[name]


def layout_name_for(vec) -> str | None:
    """The layout name for a batched env's observations, or None where they are not a
    Craftax observation (tests' probe envs)."""
    env = getattr(vec, "env", None)
    name = getattr(env, "name", None)
    layout = LAYOUTS.get(name) if isinstance(name, str) else None
    return name if layout is not None and layout.fits(vec.obs_dim) else None


def _ungrouped(a: jnp.ndarray, layout: ObsLayout, axis: int) -> jnp.ndarray:
    """The channels outside every group, along ``axis`` (the channel axis of ``a``)."""
    parts = [jax.lax.slice_in_dim(a, lo, hi, axis=axis) for lo, hi in layout.dense_channels]
    return jnp.concatenate(parts, axis=axis)


def structured_matmul(x: jnp.ndarray, kernel: jnp.ndarray, layout: ObsLayout | None):
    """``x @ kernel`` for observations ``x`` (..., D) of ``layout``; kernel (D, H).

    One kernel row gathered per cell and group, plus a dense product over the other
    channels; its kernel gradient is a scatter-add of the output gradient into the rows
    of the active channels. (A dense forward with only this gradient, through a
    custom VJP, measured no faster than this.)
    """
    if layout is None or not layout.groups:
        return x @ kernel
    lead, dim = x.shape[:-1], x.shape[-1]
    hidden = kernel.shape[-1]
    x = x.reshape(-1, dim)
    n, cells, channels = x.shape[0], layout.cells, layout.channels
    x_map = x[:, : layout.map_dim].reshape(n, cells, channels)
    k_map = kernel[: layout.map_dim].reshape(cells, channels, hidden)

    # one dense product over the ungrouped map channels (cell-major) and the rest
    x_rest = [_ungrouped(x_map, layout, axis=2).reshape(n, -1), x[:, layout.map_dim :]]
    k_rest = [_ungrouped(k_map, layout, axis=1).reshape(-1, hidden), kernel[layout.map_dim :]]
    out = jnp.concatenate(x_rest, axis=1) @ jnp.concatenate(k_rest, axis=0)
    for first, size in layout.groups:
        # code 0: no channel of the group is on (a zero row); k + 1: channel k is
        codes = x_map[..., first : first + size] @ jnp.arange(1, size + 1, dtype=x.dtype)
        codes = codes.astype(jnp.int32) + jnp.arange(cells, dtype=jnp.int32) * (size + 1)
        rows = k_map[:, first : first + size]
        table = jnp.concatenate([jnp.zeros((cells, 1, hidden), kernel.dtype), rows], axis=1)
        table = table.reshape(cells * (size + 1), hidden)

        out = out + _gather_sum(table, codes)
    return out.reshape(*lead, hidden)


ROW_BLOCK_BYTES = 512 * 1024
"""Accumulator size per block of rows in :func:`_gather_sum`: small enough to stay in
a core's cache while every cell's rows are added to it."""


def _unroll(cells: int) -> int:
    """Cells added per iteration of :func:`_gather_sum`'s loop: the largest divisor of
    ``cells`` up to 9 (Classic's 63 and Craftax's 99 cells: 9)."""
    return next(u for u in range(9, 0, -1) if cells % u == 0)


def _blocks(n: int, hidden: int) -> tuple[int, int]:
    """(rows per block, blocks) for :func:`_gather_sum` over ``n`` rows."""
    block = max(8, min(n, ROW_BLOCK_BYTES // (4 * hidden)))
    return block, -(-n // block)


@jax.custom_vjp
def _gather_sum(table: jnp.ndarray, codes: jnp.ndarray) -> jnp.ndarray:
    """(N, H): the sum over cells c of ``table[codes[:, c]]``; codes (N, cells).

    Rows are taken in blocks, and within a block one (rows, H) gather per cell is added
    to an accumulator that stays in cache. A single (N, cells, H) gather is several
    times slower on XLA:CPU (it materialises every row before summing), and so is an
    accumulator of all N rows once it outgrows the cache. The loop over cells is
    unrolled: at 16384 rows and width 512 one iteration per cell spent half its time in
    the loop itself (156 ms against 64–73 ms unrolled by 7–9, blocks of 512 KiB–1 MiB).
    The gradient (:func:`_scatter_rows`) keeps a loop of one cell per iteration: the
    transpose of the unrolled loop was slower than that.
    """
    (n, cells), hidden = codes.shape, table.shape[1]
    block, blocks = _blocks(n, hidden)
    padded = jnp.pad(codes, ((0, blocks * block - n), (0, 0))).reshape(blocks, block, cells)

    def one_block(block_codes):
        def add_cell(c, acc):
            return acc + jnp.take(table, block_codes[:, c], axis=0, mode="clip")

        zeros = jnp.zeros((block, hidden), table.dtype)
        return jax.lax.fori_loop(0, cells, add_cell, zeros, unroll=_unroll(cells))

    return jax.lax.map(one_block, padded).reshape(blocks * block, hidden)[:n]


def _scatter_rows(codes: jnp.ndarray, grad: jnp.ndarray, rows: int) -> jnp.ndarray:
    """(rows, H): the gradient of :func:`_gather_sum` for its table, given the output's
    ``grad`` (N, H): each row of ``grad`` added into the table row of every cell's code,
    block by block so that a block of ``grad`` stays in cache across the cells."""
    (n, cells), hidden = codes.shape, grad.shape[1]
    block, blocks = _blocks(n, hidden)
    pad = blocks * block - n  # padded rows carry a zero gradient
    codes = jnp.pad(codes, ((0, pad), (0, 0))).reshape(blocks, block, cells)
    grad = jnp.pad(grad, ((0, pad), (0, 0))).reshape(blocks, block, hidden)

    def one_block(table_grad, xs):
        block_codes, block_grad = xs

        def add_cell(c, acc):
            return acc.at[block_codes[:, c]].add(block_grad, mode="clip")

        return jax.lax.fori_loop(0, cells, add_cell, table_grad), None

    zeros = jnp.zeros((rows, hidden), grad.dtype)
    return jax.lax.scan(one_block, zeros, (codes, grad))[0]


def _gather_sum_fwd(table, codes):
    return _gather_sum(table, codes), (codes, table)


def _gather_sum_bwd(res, grad):
    codes, table = res
    return _scatter_rows(codes, grad, table.shape[0]), None


_gather_sum.defvjp(_gather_sum_fwd, _gather_sum_bwd)


class ObsDense(nn.Module):
    """``nn.Dense`` over an observation of ``layout``: same parameters (``kernel``,
    ``bias``), same function, computed by :func:`structured_matmul`."""

    features: int
    layout: ObsLayout | None = None
    kernel_init: nn.initializers.Initializer = nn.initializers.lecun_normal()
    bias_init: nn.initializers.Initializer = nn.initializers.zeros

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        kernel = self.param("kernel", self.kernel_init, (x.shape[-1], self.features))
        bias = self.param("bias", self.bias_init, (self.features,))
        return structured_matmul(x, kernel, self.layout) + bias
