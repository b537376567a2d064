"""Actor-critic networks (flax.linen).

PPO-FC follows paper Appendix D.3.1: separate actor and critic MLPs, each with
three tanh hidden layers, orthogonal init with gain sqrt(2), and output gains
0.01 (actor) and 1.0 (critic).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import flax.linen as nn
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class NetworkConfig:
    """Everything needed to rebuild a network from a checkpoint."""

    kind: str = "ppo_fc"
    """Network family; ``ppo_fc`` for the feed-forward baseline."""
    obs_dim: int = 0
    num_actions: int = 0
    hidden: int = 512
    """Width of every hidden layer."""
    depth: int = 3
    """Hidden layers per tower."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NetworkConfig:
        return cls(**data)


def _dense(features: int, gain: float) -> nn.Dense:
    return nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros
    )


class MLPTower(nn.Module):
    """``depth`` tanh layers of ``hidden`` units, then a linear head."""

    hidden: int
    depth: int
    out: int
    out_gain: float

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for _ in range(self.depth):
            x = nn.tanh(_dense(self.hidden, float(np.sqrt(2)))(x))
        return _dense(self.out, self.out_gain)(x)


class ActorCritic(nn.Module):
    """Separate actor and critic towers; returns (logits, value)."""

    num_actions: int
    hidden: int = 512
    depth: int = 3

    @nn.compact
    def __call__(self, obs: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        logits = MLPTower(self.hidden, self.depth, self.num_actions, 0.01, name="actor")(obs)
        value = MLPTower(self.hidden, self.depth, 1, 1.0, name="critic")(obs)
        return logits, value.squeeze(-1)


def build_network(config: NetworkConfig) -> nn.Module:
    """The flax module described by ``config``."""
    if config.kind == "ppo_fc":
        return ActorCritic(config.num_actions, config.hidden, config.depth)
    raise ValueError(f"unknown network kind {config.kind!r}")
