"""Network pieces shared by the learners (flax.linen).

PPO-FC's actor-critic follows paper Appendix D.3.1: separate actor and critic MLPs,
each with three tanh hidden layers, orthogonal init with gain sqrt(2), and output
gains 0.01 (actor) and 1.0 (critic). PPO-RND uses the same towers with a second
critic output (the intrinsic value stream).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial

import flax.linen as nn
import jax.numpy as jnp
import numpy as np

from scalar.rl.encoder import ObsDense, ObsLayout, layout_named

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
    layout: str | None = None
    """Observation layout of the first layer (``scalar.rl.encoder``); None: dense. The
    function and parameters are the same either way."""

    def to_dict(self) -> dict:
        return asdict(self)


ORTHOGONAL = nn.initializers.orthogonal


def dense(features: int, gain: float, name: str | None = None) -> nn.Dense:
    """A dense layer with orthogonal weights of ``gain`` and zero biases."""
    return nn.Dense(
        features, kernel_init=ORTHOGONAL(gain), bias_init=nn.initializers.zeros, name=name
    )


class MLP(nn.Module):
    """``depth`` layers of ``hidden`` units with ``activation``, then a linear head.

    With a ``layout``, the first layer reads a Craftax observation through
    :class:`~scalar.rl.encoder.ObsDense` (same parameters, same function)."""

    hidden: int
    depth: int
    out: int
    out_gain: float
    activation: Callable = nn.tanh
    layout: ObsLayout | None = None

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        # names as flax gives nn.Dense layers, so checkpoints read either way
        for i in range(self.depth):
            if i == 0 and self.layout is not None:
                layer = ObsDense(self.hidden, self.layout, ORTHOGONAL(SQRT2), name="Dense_0")
            else:
                layer = dense(self.hidden, SQRT2, name=f"Dense_{i}")
            x = self.activation(layer(x))
        return dense(self.out, self.out_gain, name=f"Dense_{self.depth}")(x)


class ActorCritic(nn.Module):
    """Separate actor and critic towers; returns (logits (B, A), value (B,) or (B, S))."""

    num_actions: int
    hidden: int = 512
    depth: int = 3
    value_streams: int = 1
    layout: ObsLayout | None = None

    @nn.compact
    def __call__(self, obs: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        tower = partial(MLP, self.hidden, self.depth, layout=self.layout)
        logits = tower(self.num_actions, 0.01, name="actor")(obs)
        value = tower(self.value_streams, 1.0, name="critic")(obs)
        return logits, value.squeeze(-1) if self.value_streams == 1 else value

    @classmethod
    def from_config(cls, cfg: ActorCriticConfig) -> ActorCritic:
        layout = layout_named(cfg.layout)
        return cls(cfg.num_actions, cfg.hidden, cfg.depth, cfg.value_streams, layout)
