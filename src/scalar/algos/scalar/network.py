"""SCALAR's two networks behind one interface: SCALAR-FC and SCALAR-TRXL (Appendix D.3).

Both end in the same routed experts (:mod:`scalar.algos.scalar.moe`): one actor-critic
expert per skill, stacked along a leading axis. What comes before them differs:

- ``fc``: the observation goes straight into the experts, whose first
  ``shared_layers`` layers are shared by every skill. Parameters are the MoE dict
  (the layout libraries have always had). No memory.
- ``trxl``: a gated Transformer-XL (:mod:`scalar.rl.transformer_xl`), shared by every
  skill, feeds the experts (``shared_layers=0``, two layers each). Parameters are
  ``{"backbone": ..., "heads": ...}`` and the memory is a per-env
  :class:`~scalar.rl.transformer_xl.TXLMemory`.

A :class:`SkillNet` acts one step for every env with that env's skill and memory;
learning, recording and evaluation call nothing else, so they run either network.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, Protocol

import jax
import jax.numpy as jnp

from scalar.algos.scalar.moe import MoEConfig, apply_moe, init_moe, reset_expert
from scalar.rl.transformer_xl import (
    TransformerXL,
    TransformerXLConfig,
    advance,
    empty_memory,
    refresh,
)

BACKBONES = ("fc", "trxl")


@dataclass(frozen=True)
class BackboneConfig:
    """What comes before the experts (saved in the library; absent means ``fc``)."""

    kind: str = "fc"
    obs_dim: int = 0
    """Observation width (for ``trxl``; the experts then read ``embed`` features)."""
    transformer: dict | None = None
    """TransformerXLConfig fields (``trxl`` only)."""

    def __post_init__(self) -> None:
        if self.kind not in BACKBONES:
            raise ValueError(f"backbone must be one of {', '.join(BACKBONES)}, got {self.kind!r}")
        if self.kind == "trxl" and not self.transformer:
            raise ValueError("a trxl backbone needs its transformer sizes")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def transformer_config(self) -> TransformerXLConfig:
        return TransformerXLConfig(**(self.transformer or {}))


class SkillNet(Protocol):
    """What acting, learning, recording and evaluation call on either network."""

    kind: str
    has_memory: bool
    moe: MoEConfig

    def init(self, key: jax.Array) -> Any: ...
    def reset_expert(self, params: Any, key: jax.Array, skill_id: int) -> Any: ...
    def empty_memory(self, num_envs: int) -> Any: ...
    def act(self, params: Any, memory: Any, obs: jnp.ndarray, skill: jnp.ndarray) -> tuple: ...
    def advance(self, memory: Any, step: Any, done: jnp.ndarray) -> Any: ...
    def refresh(self, params: Any, memory: Any) -> Any: ...


class FCSkillNet:
    """SCALAR-FC: routed experts over the observation, no memory."""

    kind = "fc"
    has_memory = False

    def __init__(self, moe: MoEConfig):
        self.moe = moe

    def init(self, key: jax.Array):
        return init_moe(key, self.moe)

    def reset_expert(self, params, key: jax.Array, skill_id: int):
        return reset_expert(params, init_moe(key, self.moe), skill_id)

    def empty_memory(self, num_envs: int):
        return ()

    def act(self, params, memory, obs, skill):
        """(logits (N, A), value (N,), what the step adds to the memory)."""
        logits, value = apply_moe(params, obs, skill, self.moe)
        return logits, value, ()

    def advance(self, memory, step, done):
        return ()

    def refresh(self, params, memory):
        return memory


class TRXLSkillNet:
    """SCALAR-TRXL: a shared Transformer-XL, then routed experts over its features."""

    kind = "trxl"
    has_memory = True

    def __init__(self, moe: MoEConfig, backbone: BackboneConfig):
        self.moe, self.backbone = moe, backbone
        self.transformer = backbone.transformer_config
        self.module = TransformerXL(self.transformer)

    def init(self, key: jax.Array):
        net_key, head_key = jax.random.split(key)
        memory = empty_memory(1, self.transformer)
        obs = jnp.zeros((1, 1, self.backbone.obs_dim))
        backbone = self.module.init(net_key, obs, memory.keys, memory.values, memory.count[:, None])
        return {"backbone": backbone, "heads": init_moe(head_key, self.moe)}

    def reset_expert(self, params, key: jax.Array, skill_id: int):
        fresh = init_moe(key, self.moe)
        return {**params, "heads": reset_expert(params["heads"], fresh, skill_id)}

    def empty_memory(self, num_envs: int):
        return empty_memory(num_envs, self.transformer)

    def features(self, backbone, obs, keys, values, count, window=None):
        """The transformer's output for chunks of steps: (B, G, E) and its StepOutput."""
        return self.module.apply(backbone, obs, keys, values, count, window)

    def memory_kv(self, backbone, cache):
        return self.module.apply(backbone, cache, method=TransformerXL.memory_kv)

    def act(self, params, memory, obs, skill):
        x, step = self.features(
            params["backbone"], obs[:, None], memory.keys, memory.values, memory.count[:, None]
        )
        logits, value = apply_moe(params["heads"], x[:, 0], skill, self.moe)
        return logits, value, step

    def advance(self, memory, step, done):
        return advance(memory, step, done)

    def refresh(self, params, memory):
        """``memory`` with keys and values recomputed from its inputs under ``params``."""
        return refresh(lambda cache: self.memory_kv(params["backbone"], cache), memory)


def make_skill_net(moe: MoEConfig, backbone: BackboneConfig | None = None):
    """The network a library's (or a learner's) configs describe."""
    if backbone is None or backbone.kind == "fc":
        return FCSkillNet(moe)
    return TRXLSkillNet(moe, backbone)


def trxl_heads(moe: MoEConfig, embed: int) -> MoEConfig:
    """The experts of SCALAR-TRXL: over the transformer's features, nothing shared."""
    return replace(moe, obs_dim=embed, shared_layers=0, layout=None)
