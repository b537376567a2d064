"""SCALAR-FC: a shared trunk and one expert per skill, routed by skill id (Appendix D.3).

The network has ``depth`` hidden tanh layers of ``hidden`` units; the first
``shared_layers`` are shared by every skill, the rest belong to the skill's expert,
which ends in its own actor and critic heads. Expert weights are stacked along a
leading ``max_skills`` axis, so adding a skill never changes a shape.

Routing never evaluates every expert. Samples are sorted by skill and laid out in
tiles of ``tile`` rows, each tile holding samples of a single expert (groups are
padded to whole tiles). Each tile multiplies by its own expert's weights. The work
is ``rows + max_active * (tile - 1)`` padded rows whatever the library size, where
``max_active`` bounds how many distinct skills can appear in one batch (a training
batch holds one plan: its prerequisites and the target).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class MoEConfig:
    """Everything needed to rebuild a SCALAR-FC network from a checkpoint."""

    obs_dim: int
    num_actions: int
    max_skills: int = 16
    """Experts allocated (K_max); unused experts cost memory, never compute."""
    hidden: int = 512
    depth: int = 4
    """Hidden layers in total (shared + expert); the paper's FC uses 4."""
    shared_layers: int = 1
    """Leading hidden layers shared by all skills (0-3, Appendix C.3.3)."""
    tile: int = 128
    """Largest rows per routing tile; small batches use smaller tiles (``tile_rows``)."""
    max_active: int | None = None
    """Most distinct skills in one batch (bounds the routing padding); None = max_skills.
    A batch with more distinct skills than this is routed wrongly, so callers that set
    it must guarantee the bound (the trainer uses the plan length)."""
    kind: str = "scalar_fc"

    def __post_init__(self) -> None:
        if not 0 <= self.shared_layers < self.depth:
            raise ValueError(f"shared_layers must be in [0, {self.depth - 1}]")

    def to_dict(self) -> dict:
        return asdict(self)


def _orthogonal(key, shape, gain):
    return jax.nn.initializers.orthogonal(gain)(key, shape, jnp.float32)


def _stacked(key, experts: int, fan_in: int, fan_out: int, gain: float) -> dict:
    keys = jax.random.split(key, experts)
    w = jax.vmap(lambda k: _orthogonal(k, (fan_in, fan_out), gain))(keys)
    return {"w": w, "b": jnp.zeros((experts, fan_out))}


def init_moe(key: jax.Array, cfg: MoEConfig) -> dict:
    """Parameters: shared layers, then stacked expert layers and heads."""
    keys = iter(jax.random.split(key, cfg.depth + 2))
    relu_gain = float(np.sqrt(2))
    shared, fan_in = [], cfg.obs_dim
    for _ in range(cfg.shared_layers):
        shared.append(
            {
                "w": _orthogonal(next(keys), (fan_in, cfg.hidden), relu_gain),
                "b": jnp.zeros(cfg.hidden),
            }
        )
        fan_in = cfg.hidden
    expert_layers = []
    for _ in range(cfg.depth - cfg.shared_layers):
        expert_layers.append(_stacked(next(keys), cfg.max_skills, fan_in, cfg.hidden, relu_gain))
        fan_in = cfg.hidden
    return {
        "shared": shared,
        "experts": expert_layers,
        "actor": _stacked(next(keys), cfg.max_skills, cfg.hidden, cfg.num_actions, 0.01),
        "critic": _stacked(next(keys), cfg.max_skills, cfg.hidden, 1, 1.0),
    }


def _groups(rows: int, cfg: MoEConfig) -> int:
    return min(cfg.max_active or cfg.max_skills, cfg.max_skills, rows)


def tile_rows(rows: int, cfg: MoEConfig) -> int:
    """Tile size for a batch: the padding (groups * tile) stays near a quarter of the rows.

    A power of two between 8 and ``cfg.tile``; static, since ``rows`` is a shape.
    """
    target = max(rows // (PADDING_SHARE * _groups(rows, cfg)), 1)
    tile = 8
    while tile * 2 <= min(target, cfg.tile):
        tile *= 2
    return min(tile, cfg.tile)


def padded_rows(rows: int, cfg: MoEConfig) -> int:
    """Static size of the tiled layout for a batch of ``rows`` samples."""
    tile = tile_rows(rows, cfg)
    need = rows + _groups(rows, cfg) * (tile - 1)
    return -(-need // tile) * tile


def route(skill: jnp.ndarray, cfg: MoEConfig) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Tiled layout for a batch: (slot (B,) row of each sample, tile_expert (num_tiles,)).

    Group e occupies ceil(count_e / tile) whole tiles, groups in expert order.
    """
    rows = skill.shape[0]
    total, tile = padded_rows(rows, cfg), tile_rows(rows, cfg)
    counts = jnp.bincount(skill, length=cfg.max_skills)  # (E,)
    tiles_per = -(-counts // tile)
    tile_end = jnp.cumsum(tiles_per)  # (E,) exclusive end, in tiles
    group_start = (tile_end - tiles_per) * tile  # first padded row of each group
    first_sorted = jnp.cumsum(counts) - counts  # first sorted index of each group
    order = jnp.argsort(skill, stable=True)
    sorted_skill = skill[order]
    rank = jnp.arange(rows) - first_sorted[sorted_skill]
    slot = jnp.zeros((rows,), jnp.int32).at[order].set(group_start[sorted_skill] + rank)
    tile_ids = jnp.arange(total // tile)
    tile_expert = jnp.searchsorted(tile_end, tile_ids, side="right")
    return slot, jnp.minimum(tile_expert, cfg.max_skills - 1)


PADDING_SHARE = 4
"""Tiles are sized so that the worst-case padding is about 1/PADDING_SHARE of the rows."""


@jax.custom_vjp
def tiled_matmul(x_tiles, w, b, tile_expert):
    """(num_tiles, tile, in) @ w[tile_expert] + b[tile_expert], one expert per tile.

    A scan over tiles slices one expert's weights at a time: on CPU, gathering every
    tile's weights for one batched matmul and unrolling the loop were both slower.
    The custom backward pass sums per-tile weight gradients per expert (plain
    autodiff would build a zero (experts, in, out) array for every tile).
    """

    def one_tile(_, inputs):
        x, expert = inputs
        w_e = jax.lax.dynamic_index_in_dim(w, expert, keepdims=False)
        b_e = jax.lax.dynamic_index_in_dim(b, expert, keepdims=False)
        return None, x @ w_e + b_e

    return jax.lax.scan(one_tile, None, (x_tiles, tile_expert))[1]


def _tiled_fwd(x_tiles, w, b, tile_expert):
    return tiled_matmul(x_tiles, w, b, tile_expert), (x_tiles, w, b, tile_expert)


def _tiled_bwd(res, g_tiles):
    x_tiles, w, b, tile_expert = res

    def input_grad(_, inputs):
        g, expert = inputs
        w_e = jax.lax.dynamic_index_in_dim(w, expert, keepdims=False)
        return None, g @ w_e.T

    dx = jax.lax.scan(input_grad, None, (g_tiles, tile_expert))[1]
    # Per-tile weight gradients in one batched matmul, summed per expert. Tiles of an
    # expert are contiguous, and this never carries an (experts, in, out) array
    # through a loop.
    dw_tiles = jnp.einsum("tri,tro->tio", x_tiles, g_tiles)
    experts = w.shape[0]
    dw = jax.ops.segment_sum(dw_tiles, tile_expert, experts, indices_are_sorted=True)
    db = jax.ops.segment_sum(g_tiles.sum(1), tile_expert, experts, indices_are_sorted=True)
    return dx, dw, db, None


tiled_matmul.defvjp(_tiled_fwd, _tiled_bwd)


def _expert_dense(x_tiles, layer, tile_expert):
    return tiled_matmul(x_tiles, layer["w"], layer["b"], tile_expert)


def apply_moe(params: dict, obs: jnp.ndarray, skill: jnp.ndarray, cfg: MoEConfig):
    """(logits (B, A), value (B,)) with each sample routed to its skill's expert."""
    x = obs
    for layer in params["shared"]:
        x = jnp.tanh(x @ layer["w"] + layer["b"])
    skill = jnp.clip(skill.astype(jnp.int32), 0, cfg.max_skills - 1)
    slot, tile_expert = route(skill, cfg)
    total = padded_rows(skill.shape[0], cfg)
    tiles = jnp.zeros((total, x.shape[-1]), x.dtype).at[slot].set(x)
    tiles = tiles.reshape(tile_expert.shape[0], total // tile_expert.shape[0], -1)
    for layer in params["experts"]:
        tiles = jnp.tanh(_expert_dense(tiles, layer, tile_expert))
    logits = _expert_dense(tiles, params["actor"], tile_expert).reshape(total, -1)[slot]
    value = _expert_dense(tiles, params["critic"], tile_expert).reshape(total)[slot]
    return logits, value


def apply_moe_dense(params: dict, obs: jnp.ndarray, skill: jnp.ndarray, cfg: MoEConfig):
    """Reference: evaluate every expert on every sample and pick (tests only; E x cost)."""
    x = obs
    for layer in params["shared"]:
        x = jnp.tanh(x @ layer["w"] + layer["b"])
    h = jnp.broadcast_to(x, (cfg.max_skills,) + x.shape)
    for layer in params["experts"]:
        h = jnp.tanh(jnp.einsum("ebi,eio->ebo", h, layer["w"]) + layer["b"][:, None])
    logits = jnp.einsum("ebi,eio->ebo", h, params["actor"]["w"]) + params["actor"]["b"][:, None]
    value = jnp.einsum("ebi,eio->ebo", h, params["critic"]["w"]) + params["critic"]["b"][:, None]
    idx = jnp.arange(obs.shape[0])
    return logits[skill, idx], value[skill, idx, 0]
