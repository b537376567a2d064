"""SCALAR-FC: a shared trunk and one expert per skill, routed by skill id (Appendix D.3).

The network has ``depth`` hidden tanh layers of ``hidden`` units; the first
``shared_layers`` are shared by every skill, the rest belong to the skill's expert,
which ends in its own actor and critic heads. Expert weights are stacked along a
leading ``max_skills`` axis, so adding a skill never changes a shape.

Routing never evaluates every expert. Samples are sorted by skill and laid out in
tiles of ``tile`` rows, each tile holding samples of a single expert (groups are
padded to whole tiles). A loop over the experts present slices each one's weights
once and multiplies its tiles (``grouped_matmul``). The work
is ``rows + max_active * (tile - 1)`` padded rows whatever the library size, where
``max_active`` bounds how many distinct skills can appear in one batch (a training
batch holds one plan: its prerequisites and the target).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import numpy as np

from scalar.rl.encoder import layout_named, structured_matmul


@dataclass(frozen=True)
class MoEConfig:
    """Everything needed to rebuild a SCALAR-FC network from a checkpoint.

    Built from a ScalarConfig by ``scalar.algos.scalar.learner.moe_config``, and read
    back from a saved library; no field has a default of its own.
    """

    obs_dim: int
    num_actions: int
    max_skills: int
    """Experts allocated (K_max); unused experts cost memory, never compute."""
    hidden: int
    depth: int
    """Hidden layers in total (shared + expert); the paper's FC uses 4."""
    shared_layers: int
    """Leading hidden layers shared by all skills (0-3, Appendix C.3.3)."""
    tile: int
    """Largest rows per routing tile; small batches use smaller tiles (``tile_rows``)."""
    max_active: int
    """Most distinct skills in one batch (bounds the routing padding). A batch with more
    distinct skills than this is routed wrongly, so the learner refuses such plans."""
    layout: str | None = None
    """Observation layout of the first shared layer (``scalar.rl.encoder``; None:
    dense, as in libraries saved before it). Same function and parameters either way."""

    def __post_init__(self) -> None:
        if not 0 <= self.shared_layers < self.depth:
            raise ValueError(f"shared_layers must be in [0, {self.depth - 1}]")
        if not 1 <= self.max_active <= self.max_skills:
            raise ValueError(f"max_active must be in [1, {self.max_skills}]")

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
    return min(cfg.max_active, rows)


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


def route(skill: jnp.ndarray, cfg: MoEConfig) -> jnp.ndarray:
    """Tiled layout for a batch: the row (B,) of each sample in the padded tiles.

    Group e occupies ceil(count_e / tile) whole tiles, groups in expert order (the
    tiles ``groups_of`` gives each expert).
    """
    rows = skill.shape[0]
    tile = tile_rows(rows, cfg)
    counts = jnp.bincount(skill, length=cfg.max_skills)  # (E,)
    tiles_per = -(-counts // tile)
    tile_end = jnp.cumsum(tiles_per)  # (E,) exclusive end, in tiles
    group_start = (tile_end - tiles_per) * tile  # first padded row of each group
    first_sorted = jnp.cumsum(counts) - counts  # first sorted index of each group
    order = jnp.argsort(skill, stable=True)
    sorted_skill = skill[order]
    rank = jnp.arange(rows) - first_sorted[sorted_skill]
    return jnp.zeros((rows,), jnp.int32).at[order].set(group_start[sorted_skill] + rank)


PADDING_SHARE = 4
"""Tiles are sized so that the worst-case padding is about 1/PADDING_SHARE of the rows."""


CHUNK_TILES = 4
"""Tiles of one expert multiplied together when the group has that many: fewer, larger
matmuls (a loop of tile matmuls is about 1.45x one matmul of all rows on CPU)."""


def _each_chunk(first, count, body, carry, num_tiles: int):
    """``body(tile, width, carry)`` over a group's tiles: chunks of CHUNK_TILES (fewer
    when the layout has fewer tiles), then single tiles (``width`` is static)."""
    size = min(CHUNK_TILES, num_tiles)
    chunks = count // size
    carry = jax.lax.fori_loop(0, chunks, lambda j, c: body(first + j * size, size, c), carry)
    rest = first + chunks * size
    return jax.lax.fori_loop(0, count - chunks * size, lambda i, c: body(rest + i, 1, c), carry)


def _rows(tiles, t, width):
    """Tiles t .. t+width-1 as one (width * tile, features) block."""
    block = jax.lax.dynamic_slice_in_dim(tiles, t, width, axis=0)
    return block.reshape(-1, tiles.shape[-1])


def _put(tiles, rows, t, width):
    return jax.lax.dynamic_update_slice_in_dim(tiles, rows.reshape(width, -1, rows.shape[-1]), t, 0)


def _forward_groups(x_tiles, weight_of, groups, out_dim: int):
    """(num_tiles, tile, in) -> (num_tiles, tile, out): each group's tiles @ the weights
    ``weight_of(g)`` gives it, once per group; tiles of no group stay zero (padding)."""
    expert, first, count = groups
    out = jnp.zeros(x_tiles.shape[:2] + (out_dim,), x_tiles.dtype)

    def group(g, y):
        w_e, b_e = weight_of(g)

        def block(t, width, y):
            return _put(y, _rows(x_tiles, t, width) @ w_e + b_e, t, width)

        return _each_chunk(first[g], count[g], block, y, x_tiles.shape[0])

    return jax.lax.fori_loop(0, expert.shape[0], group, out)


def _backward_groups(x_tiles, g_tiles, weight_of, groups, grads, start, fold, wanted=None):
    """(dx, weight gradients) of ``_forward_groups``.

    Each group's gradient accumulates from ``start(g, grads)`` and is folded back by
    ``fold(g, grads, dw, db)``; ``wanted(g)`` (None: every group) says whether group g's
    weights need one at all, so a group of fixed weights costs only its dx.
    """
    expert, first, count = groups

    def group(g, carry):
        dx, grads = carry
        w_t = weight_of(g)[0].T  # once per group, not per tile
        need = None if wanted is None else wanted(g)

        def block(t, width, inner):
            dx, dw_e, db_e = inner
            x, gy = _rows(x_tiles, t, width), _rows(g_tiles, t, width)
            dx = _put(dx, gy @ w_t, t, width)
            if need is None:
                return dx, dw_e + x.T @ gy, db_e + gy.sum(0)
            dw_e, db_e = jax.lax.cond(
                need, lambda: (dw_e + x.T @ gy, db_e + gy.sum(0)), lambda: (dw_e, db_e)
            )
            return dx, dw_e, db_e

        dx, dw_e, db_e = _each_chunk(
            first[g], count[g], block, (dx,) + start(g, grads), x_tiles.shape[0]
        )
        return dx, fold(g, grads, dw_e, db_e)

    return jax.lax.fori_loop(0, expert.shape[0], group, (jnp.zeros_like(x_tiles), grads))


@jax.custom_vjp
def grouped_matmul(x_tiles, w, b, groups):
    """(num_tiles, tile, in) -> (num_tiles, tile, out): each group's tiles @ its expert.

    ``groups`` = (expert (G,), first tile (G,), tile count (G,)) of the experts present.
    One loop over groups slices each expert's weights once; an inner loop multiplies
    the group's tiles, CHUNK_TILES at a time, in place. Tiles of no group stay zero
    (they hold only padding). On CPU a per-tile weight slice costs as much as the matmul.
    """
    expert = groups[0]
    return _forward_groups(x_tiles, lambda g: (w[expert[g]], b[expert[g]]), groups, w.shape[-1])


def _grouped_fwd(x_tiles, w, b, groups):
    return grouped_matmul(x_tiles, w, b, groups), (x_tiles, w, b, groups)


def _grouped_bwd(res, g_tiles):
    x_tiles, w, b, groups = res
    expert = groups[0]
    dx, (dw, db) = _backward_groups(
        x_tiles,
        g_tiles,
        lambda g: (w[expert[g]], b[expert[g]]),
        groups,
        (jnp.zeros_like(w), jnp.zeros_like(b)),
        start=lambda g, grads: (jnp.zeros_like(w[0]), jnp.zeros_like(b[0])),
        fold=lambda g, grads, dw_e, db_e: (
            grads[0].at[expert[g]].add(dw_e),
            grads[1].at[expert[g]].add(db_e),
        ),
    )
    return dx, dw, db, None


grouped_matmul.defvjp(_grouped_fwd, _grouped_bwd)


def _owned_weights(w, b, fixed_w, fixed_b, expert, own):
    def weight_of(g):
        return jax.lax.cond(
            expert[g] == own, lambda: (w, b), lambda: (fixed_w[expert[g]], fixed_b[expert[g]])
        )

    return weight_of


@jax.custom_vjp
def owned_matmul(x_tiles, w, b, fixed_w, fixed_b, groups, own):
    """``grouped_matmul`` where expert ``own`` takes the weights ``w`` (in, out), ``b``
    (out,) and every other expert its row of ``fixed_w``, ``fixed_b``. Only ``w``, ``b``
    and the input are differentiated: the fixed experts' weight products are skipped."""
    weight_of = _owned_weights(w, b, fixed_w, fixed_b, groups[0], own)
    return _forward_groups(x_tiles, weight_of, groups, w.shape[-1])


def _owned_fwd(x_tiles, w, b, fixed_w, fixed_b, groups, own):
    out = owned_matmul(x_tiles, w, b, fixed_w, fixed_b, groups, own)
    return out, (x_tiles, w, b, fixed_w, fixed_b, groups, own)


def _owned_bwd(res, g_tiles):
    x_tiles, w, b, fixed_w, fixed_b, groups, own = res
    expert = groups[0]
    dx, (dw, db) = _backward_groups(
        x_tiles,
        g_tiles,
        _owned_weights(w, b, fixed_w, fixed_b, expert, own),
        groups,
        (jnp.zeros_like(w), jnp.zeros_like(b)),
        start=lambda g, grads: grads,  # own's groups accumulate in place; others add nothing
        fold=lambda g, grads, dw_e, db_e: (dw_e, db_e),
        wanted=lambda g: expert[g] == own,
    )
    return dx, dw, db, None, None, None, None


owned_matmul.defvjp(_owned_fwd, _owned_bwd)


def groups_of(skill: jnp.ndarray, cfg: MoEConfig):
    """(expert, first tile, tile count) of each expert present, up to the routing bound."""
    rows = skill.shape[0]
    tile = tile_rows(rows, cfg)
    counts = jnp.bincount(skill, length=cfg.max_skills)
    tiles_per = -(-counts // tile)
    start = jnp.cumsum(tiles_per) - tiles_per
    present = jnp.nonzero(counts > 0, size=_groups(rows, cfg), fill_value=0)[0]
    valid = jnp.arange(present.shape[0]) < (counts > 0).sum()
    return present, start[present], jnp.where(valid, tiles_per[present], 0)


def apply_moe(
    params: dict,
    obs: jnp.ndarray,
    skill: jnp.ndarray,
    cfg: MoEConfig,
    fixed: dict | None = None,
    own=None,
):
    """(logits (B, A), value (B,)) with each sample routed to its skill's expert.

    With ``fixed`` (parameters of the same layout), expert ``own`` (a () int) is
    ``params``' (expert-stacked leaves of one row) and every other expert is
    ``fixed``'s, which takes no gradient: the update of one skill's expert among its
    plan's (``ScalarConfig.train_experts``). The shared layers are ``params``' either way.
    """
    x = obs
    for i, layer in enumerate(params["shared"]):
        layout = layout_named(cfg.layout) if i == 0 else None
        x = jnp.tanh(structured_matmul(x, layer["w"], layout) + layer["b"])
    skill = jnp.clip(skill.astype(jnp.int32), 0, cfg.max_skills - 1)
    slot = route(skill, cfg)
    groups = groups_of(skill, cfg)
    total, tile = padded_rows(skill.shape[0], cfg), tile_rows(skill.shape[0], cfg)
    tiles = jnp.zeros((total, x.shape[-1]), x.dtype).at[slot].set(x)
    tiles = tiles.reshape(total // tile, tile, -1)

    def dense(tiles, name, i=None):
        layer = params[name] if i is None else params[name][i]
        if fixed is None:
            return grouped_matmul(tiles, layer["w"], layer["b"], groups)
        other = jax.lax.stop_gradient(fixed[name] if i is None else fixed[name][i])
        w, b = layer["w"][0], layer["b"][0]
        return owned_matmul(tiles, w, b, other["w"], other["b"], groups, own)

    for i in range(len(params["experts"])):
        tiles = jnp.tanh(dense(tiles, "experts", i))
    logits = dense(tiles, "actor").reshape(total, -1)[slot]
    value = dense(tiles, "critic").reshape(total)[slot]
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


# -- the parameter layout: which subtrees are stacked per expert -------------------------
EXPERT_KEYS = ("experts", "actor", "critic")
"""Parameter subtrees stacked along a leading expert axis (``shared`` is not)."""


def active_experts(plan, cfg: MoEConfig) -> jnp.ndarray:
    """(max_active,) sorted distinct expert ids of ``plan`` (PlanArrays), padded with
    max_skills. The padding id is out of range: gathers clip it, scatters drop it."""
    steps = jnp.arange(plan.skills.shape[0])
    ids = jnp.where(steps < plan.length, plan.skills, cfg.max_skills)
    return jnp.unique(ids, size=cfg.max_active, fill_value=cfg.max_skills).astype(jnp.int32)


def _is_params(node) -> bool:
    return isinstance(node, dict) and "experts" in node


def take_experts(tree, active: jnp.ndarray):
    """``tree`` (params, or an optimizer state holding params-shaped moments) with every
    expert-stacked leaf cut to the rows ``active`` (out-of-range ids clipped)."""

    def take(node):
        if not _is_params(node):
            return node
        return {
            k: jax.tree.map(lambda x: x[active], v) if k in EXPERT_KEYS else v
            for k, v in node.items()
        }

    return jax.tree.map(take, tree, is_leaf=_is_params)


def put_experts(full, compact, active: jnp.ndarray):
    """``compact`` written back into ``full``: rows ``active`` of the expert-stacked
    leaves (out-of-range ids dropped); everything else is taken from ``compact``."""

    def put(f, c):
        if not _is_params(f):
            return c
        return {
            k: jax.tree.map(lambda a, b: a.at[active].set(b, mode="drop"), f[k], c[k])
            if k in EXPERT_KEYS
            else c[k]
            for k in f
        }

    return jax.tree.map(put, full, compact, is_leaf=_is_params)


def reset_expert(params: dict, fresh: dict, skill_id: int) -> dict:
    """``params`` with expert ``skill_id`` (its layers and heads) replaced by ``fresh``'s."""
    out = dict(params)
    for name in EXPERT_KEYS:
        out[name] = jax.tree.map(
            lambda p, f: p.at[skill_id].set(f[skill_id]), params[name], fresh[name]
        )
    return out
