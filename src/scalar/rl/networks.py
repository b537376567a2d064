"""Network pieces shared by the learners (flax.linen).

PPO-FC's actor-critic follows paper Appendix D.3.1: separate actor and critic MLPs,
each with three tanh hidden layers, orthogonal init with gain sqrt(2), and output
gains 0.01 (actor) and 1.0 (critic). PPO-RND uses the same towers with a second
critic output (the intrinsic value stream).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import flax.linen as nn
import jax.numpy as jnp
import numpy as np

SQRT2 = float(np.sqrt(2))


@dataclass(frozen=True)
class ActorCriticConfig:
    """Everything needed to rebuild an :class:`ActorCritic` from a checkpoint."""

    obs_dim: int
    num_actions: int
    hidden: int = 512
    """Width of every hidden layer."""
    depth: int = 3
    """Hidden layers per tower."""
    value_streams: int = 1
    """Critic outputs: 1, or 2 for RND's extrinsic and intrinsic values."""

    def to_dict(self) -> dict:
        return asdict(self)


def dense(features: int, gain: float) -> nn.Dense:
    """A dense layer with orthogonal weights of ``gain`` and zero biases."""
    return nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros
    )


class MLP(nn.Module):
    """``depth`` layers of ``hidden`` units with ``activation``, then a linear head."""

    hidden: int
    depth: int
    out: int
    out_gain: float
    activation: Callable = nn.tanh

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for _ in range(self.depth):
            x = self.activation(dense(self.hidden, SQRT2)(x))
        return dense(self.out, self.out_gain)(x)


class ActorCritic(nn.Module):
    """Separate actor and critic towers; returns (logits (B, A), value (B,) or (B, S))."""

    num_actions: int
    hidden: int = 512
    depth: int = 3
    value_streams: int = 1

    @nn.compact
    def __call__(self, obs: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        logits = MLP(self.hidden, self.depth, self.num_actions, 0.01, name="actor")(obs)
        value = MLP(self.hidden, self.depth, self.value_streams, 1.0, name="critic")(obs)
        return logits, value.squeeze(-1) if self.value_streams == 1 else value

    @classmethod
    def from_config(cls, cfg: ActorCriticConfig) -> ActorCritic:
        return cls(cfg.num_actions, cfg.hidden, cfg.depth, cfg.value_streams)
