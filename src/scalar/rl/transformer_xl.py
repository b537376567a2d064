"""A gated Transformer-XL backbone (paper Appendix D, PPO-TRXL) with a step-wise memory.

The observation is projected to ``embed`` features and passes ``num_layers`` pre-norm
layers (Parisotto et al.'s GTrXL): relative positional multi-head attention over the
layer's cached inputs of the last ``memory_len`` steps plus the current ones, a GRU
gate in place of each residual (bias ``gating_bias`` so a layer starts near the
identity), and a GELU feed-forward block.

Memory is plain arrays, one per env: the inputs each layer saw at the last
``memory_len`` steps (oldest first), their attention keys and values, and how many
of them belong to the current episode. Keeping the projected keys and values means
a step projects only itself, not its whole window; they are recomputed from the
inputs whenever the parameters change, so acting sees exactly what recomputing the
window at every step would. A step attends only to keys of its own episode, so nothing leaks across an
episode boundary. Because the memory is data, it can be saved and restored beside an
env's state like anything else.

Attention is written once for a chunk of G queries over K = memory_len + G keys: key
j of the chunk stands ``memory_len + i - j`` steps before query i, and is visible to
it when that distance is at least 0 and at most the query's episode count.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from scalar.rl.encoder import ObsDense, layout_named


@dataclass(frozen=True)
class TransformerXLConfig:
    """The backbone's sizes (saved in checkpoints)."""

    embed: int = 256
    """Width of the projection, the attention and the feed-forward block."""
    num_heads: int = 8
    num_layers: int = 2
    memory_len: int = 128
    """Cached steps per layer (keys and values come from them and the current step)."""
    gating_bias: float = 2.0
    layout: str | None = None
    """Observation layout of the embedding (``scalar.rl.encoder``); None: dense. Same
    function and parameters either way."""

    def to_dict(self) -> dict:
        return asdict(self)


@struct.dataclass
class StepOutput:
    """What the backbone computed for a chunk of G steps, beside its output."""

    inputs: jnp.ndarray  # (B, G, L, E) each layer's inputs
    keys: jnp.ndarray  # (B, G, L, H, d) their attention keys
    values: jnp.ndarray  # (B, G, L, H, d)


@struct.dataclass
class TXLMemory:
    """Per-env memory between steps.

    ``cache`` holds what each layer saw (training recomputes keys from it with the
    current parameters); ``keys`` and ``values`` are those inputs already projected,
    so acting projects only the new step. They are recomputed from ``cache`` when
    the parameters change (at the start of every rollout).
    """

    cache: jnp.ndarray  # (N, M, L, E) each layer's inputs at the last M steps, oldest first
    keys: jnp.ndarray  # (N, M, L, H, d) the same steps' attention keys
    values: jnp.ndarray  # (N, M, L, H, d)
    count: jnp.ndarray  # (N,) int32: how many cached steps belong to the current episode


def empty_memory(num_envs: int, cfg: TransformerXLConfig) -> TXLMemory:
    m, layers, e, h = cfg.memory_len, cfg.num_layers, cfg.embed, cfg.num_heads
    kv = jnp.zeros((num_envs, m, layers, h, e // h))
    return TXLMemory(jnp.zeros((num_envs, m, layers, e)), kv, kv, jnp.zeros((num_envs,), jnp.int32))


def _push(buffer: jnp.ndarray, item: jnp.ndarray) -> jnp.ndarray:
    return jnp.concatenate([buffer[:, 1:], item[:, None]], axis=1)


def advance(memory: TXLMemory, step: StepOutput, done: jnp.ndarray) -> TXLMemory:
    """The memory after a step (``step`` is what the backbone returned for it, one
    step per env); ``done`` (N,) ends the episode, so the next step sees an empty window."""
    limit = memory.cache.shape[1]
    count = jnp.where(done, 0, jnp.minimum(memory.count + 1, limit))
    return TXLMemory(
        _push(memory.cache, step.inputs[:, 0]),
        _push(memory.keys, step.keys[:, 0]),
        _push(memory.values, step.values[:, 0]),
        count.astype(jnp.int32),
    )


def sinusoid(positions: jnp.ndarray, dim: int) -> jnp.ndarray:
    """(P,) distances -> (P, dim) sinusoidal embeddings (sines, then cosines)."""
    inv_freq = 1.0 / (10000 ** (np.arange(0, dim, 2) / dim))
    angles = positions[:, None] * inv_freq[None]
    return jnp.concatenate([jnp.sin(angles), jnp.cos(angles)], axis=-1)


def chunk_distances(memory_len: int, chunk: int) -> np.ndarray:
    """(G, M + G) steps from each key back to each query (negative: a future key)."""
    i = np.arange(chunk)[:, None]
    j = np.arange(memory_len + chunk)[None, :]
    return memory_len + i - j


class RelativeAttention(nn.Module):
    """Multi-head attention with Transformer-XL relative positions (content and
    position terms, with learned global biases u and v)."""

    embed: int
    num_heads: int

    def setup(self):
        h, d = self.num_heads, self.embed // self.num_heads
        self.query_proj = nn.DenseGeneral((h, d))
        self.key_proj = nn.DenseGeneral((h, d))
        self.value_proj = nn.DenseGeneral((h, d))
        self.position_proj = nn.DenseGeneral((h, d), use_bias=False)
        self.u_bias = self.param("u", nn.initializers.zeros, (h, d))
        self.v_bias = self.param("v", nn.initializers.zeros, (h, d))
        self.out_proj = nn.DenseGeneral(self.embed, axis=(-2, -1))

    def keys_values(self, normed):
        """(B, K, E) normalised inputs -> keys, values (B, K, H, d)."""
        return self.key_proj(normed), self.value_proj(normed)

    def __call__(self, normed, mem_keys, mem_values, visible, distances, num_pos):
        # normed (B, G, E); mem_* (B, K - G, H, d); visible (B, G, K);
        # distances (G, K), or (B, G, K) when each env has its own layout
        q = self.query_proj(normed)
        k_new, v_new = self.keys_values(normed)
        k = jnp.concatenate([mem_keys, k_new], axis=1)
        v = jnp.concatenate([mem_values, v_new], axis=1)
        r = self.position_proj(sinusoid(jnp.arange(num_pos, dtype=jnp.float32), self.embed))
        content = jnp.einsum("bghd,bkhd->bhgk", q + self.u_bias, k)
        by_distance = jnp.einsum("bghd,phd->bhgp", q + self.v_bias, r)  # (B, H, G, P)
        index = jnp.clip(distances, 0, num_pos - 1)
        index = index[:, None] if index.ndim == 3 else index[None, None]
        position = jnp.take_along_axis(
            by_distance, jnp.broadcast_to(index, by_distance.shape[:3] + index.shape[-1:]), axis=-1
        )
        scores = (content + position) / np.sqrt(q.shape[-1])
        scores = jnp.where(visible[:, None], scores, jnp.finfo(scores.dtype).min)
        weights = jax.nn.softmax(scores, axis=-1)
        out = jnp.einsum("bhgk,bkhd->bghd", weights, v)
        return self.out_proj(out), k_new, v_new


class GRUGate(nn.Module):
    """out = (1 - z) * x + z * h, with the update gate biased shut by ``bias``."""

    embed: int
    bias: float

    @nn.compact
    def __call__(self, x, y):
        dense = lambda name: nn.Dense(self.embed, use_bias=False, name=name)  # noqa: E731
        gate_bias = self.param("gate_bias", nn.initializers.constant(self.bias), (self.embed,))
        r = jax.nn.sigmoid(dense("wr")(y) + dense("ur")(x))
        z = jax.nn.sigmoid(dense("wz")(y) + dense("uz")(x) - gate_bias)
        h = jnp.tanh(dense("wg")(y) + dense("ug")(r * x))
        return (1.0 - z) * x + z * h


class GatedLayer(nn.Module):
    """Pre-norm relative attention and a GELU feed-forward block, each gated."""

    embed: int
    num_heads: int
    gating_bias: float

    def setup(self):
        self.attention_norm = nn.LayerNorm()
        self.attention = RelativeAttention(self.embed, self.num_heads)
        self.attention_gate = GRUGate(self.embed, self.gating_bias)
        self.ffn_norm = nn.LayerNorm()
        self.ffn_in = nn.Dense(self.embed)
        self.ffn_out = nn.Dense(self.embed)
        self.ffn_gate = GRUGate(self.embed, self.gating_bias)

    def memory_kv(self, cached):
        """Keys and values of cached inputs (B, M, E)."""
        return self.attention.keys_values(self.attention_norm(cached))

    def __call__(self, x, mem_keys, mem_values, visible, distances, num_pos):
        # x (B, G, E) this chunk's inputs
        attended, k, v = self.attention(
            self.attention_norm(x), mem_keys, mem_values, visible, distances, num_pos
        )
        y = self.attention_gate(x, nn.relu(attended))
        f = self.ffn_out(nn.gelu(self.ffn_in(self.ffn_norm(y))))
        return self.ffn_gate(y, nn.relu(f)), k, v


class TransformerXL(nn.Module):
    """(obs (B, G, D), mem keys/values (B, M, L, H, d), count (B, G)) -> (out (B, G, E), StepOutput).

    ``count[b, i]`` is how many of the steps before query i belong to its episode
    (at most M). ``window`` = (visible (B, G, K), distances (B, G, K)) replaces the
    layout that ``count`` implies, for a memory of K - G keys laid out otherwise
    (:func:`restore_windows`); distances past M + G - 1 must be invisible.
    """

    cfg: TransformerXLConfig

    def setup(self):
        cfg = self.cfg
        self.embed = ObsDense(cfg.embed, layout_named(cfg.layout))
        self.layers = [
            GatedLayer(cfg.embed, cfg.num_heads, cfg.gating_bias) for _ in range(cfg.num_layers)
        ]

    def memory_kv(self, cache):
        """(B, M, L, E) cached inputs -> keys, values (B, M, L, H, d) with these parameters."""
        kvs = [layer.memory_kv(cache[:, :, i]) for i, layer in enumerate(self.layers)]
        return jnp.stack([k for k, _ in kvs], axis=2), jnp.stack([v for _, v in kvs], axis=2)

    def __call__(self, obs, mem_keys, mem_values, count, window=None):
        chunk = obs.shape[1]
        num_pos = self.cfg.memory_len + chunk
        if window is None:
            distances = jnp.asarray(chunk_distances(self.cfg.memory_len, chunk))
            visible = (distances[None] >= 0) & (distances[None] <= count[:, :, None])
        else:
            visible, distances = window
        x = self.embed(obs)
        inputs, keys, values = [], [], []
        for i, layer in enumerate(self.layers):
            inputs.append(x)
            x, k, v = layer(x, mem_keys[:, :, i], mem_values[:, :, i], visible, distances, num_pos)
            keys.append(k)
            values.append(v)
        stack = lambda xs: jnp.stack(xs, axis=2)  # noqa: E731
        return x, StepOutput(stack(inputs), stack(keys), stack(values))


def chunk_counts(counts: jnp.ndarray, chunk: int) -> jnp.ndarray:
    """(N, T) acting-time counts split into (C, N, G) chunks of the rollout."""
    n, t = counts.shape
    return jnp.swapaxes(counts.reshape(n, t // chunk, chunk), 0, 1)


def chunk_caches(start: jnp.ndarray, inputs: jnp.ndarray, chunk: int) -> jnp.ndarray:
    """The cached window before each chunk: (C, N, M, L, E).

    ``start`` (N, M, L, E) is the memory at the rollout's start and ``inputs``
    (N, T, L, E) the layer inputs recorded while acting; chunk c starting at step
    t0 = c * G caches the M steps before t0.
    """
    memory_len = start.shape[1]
    history = jnp.concatenate([start, inputs], axis=1)  # (N, M + T, L, E)
    starts = np.arange(inputs.shape[1] // chunk) * chunk
    return jnp.stack([history[:, s : s + memory_len] for s in starts])


def recompute_chunks(fn, start, inputs, obs, chunk: int, *per_chunk):
    """Recompute a minibatch of sequences chunk by chunk, with gradient.

    ``fn(obs (N, G, D), cache (N, M, L, E), *args)`` runs one chunk against the window
    cached before it; it is vmapped over the rollout's C chunks. ``start`` (N, M, L, E)
    is the memory at the rollout's start, ``inputs`` (N, T, L, E) the layer inputs
    recorded while acting, ``obs`` (N, T, D), and each of ``per_chunk`` is (C, N, ...).
    Returns ``fn``'s outputs laid out (N, T, ...).
    """
    n, t = obs.shape[:2]
    caches = chunk_caches(start, inputs, chunk)  # (C, N, M, L, E)
    chunks = jnp.swapaxes(obs.reshape(n, t // chunk, chunk, -1), 0, 1)  # (C, N, G, D)
    out = jax.vmap(fn)(chunks, caches, *per_chunk)  # (C, N, G, ...)
    return jax.tree.map(lambda y: jnp.swapaxes(y, 0, 1).reshape((n, t) + y.shape[3:]), out)


def refresh(memory_kv, memory: TXLMemory) -> TXLMemory:
    """``memory`` with keys and values recomputed from its cached inputs by
    ``memory_kv(cache) -> (keys, values)`` (the current parameters')."""
    keys, values = memory_kv(memory.cache)
    return memory.replace(keys=keys, values=values)


def restore_windows(count, restart, chunk: int, memory_len: int):
    """Attention layouts for training chunks of a rollout in which memories were restored.

    ``count`` (N, T) is each step's episode window at acting time and ``restart``
    (N, T) marks the first step after a restored memory (a frontier's). Chunk c's keys
    are laid out as [restored memory (M)] + [the M steps before the chunk] + [the
    chunk's G steps], the restored memory being the one in use at the chunk's end.
    A step after a restart at r sees the restored memory's entries (the most recent at
    distance t - r + 1) and the rollout's steps from r on; the steps before r belong
    to an earlier episode. A step with no restart before it in the rollout sees the
    plain layout (count alone).

    Returns (visible (C, N, G, 2M + G), distances (C, N, G, 2M + G)).
    """
    n, t = count.shape
    m, g = memory_len, chunk
    steps = jnp.arange(t)
    last = jax.lax.cummax(jnp.where(restart, steps[None], -1), axis=1)  # (N, T)
    split = lambda x: jnp.swapaxes(x.reshape(n, t // g, g), 0, 1)  # noqa: E731 (C, N, G)
    count, last, now = split(count), split(last), split(jnp.broadcast_to(steps, (n, t)))
    start = now[..., :1]  # (C, N, 1) first step of each chunk
    q = now[..., None]  # (C, N, G, 1) global step of each query
    r, n_vis = last[..., None], count[..., None]
    pos = jnp.arange(m)
    # restored memory: entry p was (M - p) steps before the restart
    d_restored = jnp.broadcast_to(q - r + (m - pos), q.shape[:3] + (m,))
    v_restored = (r >= 0) & (d_restored <= n_vis)
    # the M steps before the chunk, then the chunk's own steps: global steps k
    k = jnp.concatenate(
        [jnp.broadcast_to(start - m + pos, start.shape[:2] + (m,)), start + jnp.arange(g)],
        axis=-1,
    )[:, :, None]  # (C, N, 1, M + G)
    d_rollout = jnp.broadcast_to(q - k, q.shape[:3] + (m + g,))
    v_rollout = (d_rollout >= 0) & (d_rollout <= n_vis) & ((r < 0) | (k >= r))
    visible = jnp.concatenate([v_restored, v_rollout], axis=-1)
    distances = jnp.concatenate([d_restored, d_rollout], axis=-1)
    return visible, distances
