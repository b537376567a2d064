"""PPO configuration: a frozen dataclass, the paper's and a laptop's values, and derived sizes."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters (paper Table 3 by default)."""

    num_envs: int = 1024
    """Parallel environments."""
    num_steps: int = 64
    """Steps per env per rollout."""
    update_epochs: int = 4
    """Passes over each rollout."""
    num_minibatches: int = 8
    """Minibatches per epoch."""
    lr: float = 2e-4
    """Adam learning rate (start of the linear anneal)."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly to zero over the run."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.8
    """GAE lambda."""
    clip_eps: float = 0.2
    """PPO ratio and value clip."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""
    hidden: int = 512
    """Hidden width of the actor and critic towers."""
    depth: int = 3
    """Hidden layers per tower."""
    encoder: str = "structured"
    """First layer over a Craftax observation: ``structured`` (the same function and
    parameters as ``dense``, computed from the observation's one-hot map channels;
    ``scalar.rl.encoder``) or ``dense``."""

    def __post_init__(self) -> None:
        if self.encoder not in ("structured", "dense"):
            raise ValueError(f"encoder must be structured or dense, not {self.encoder!r}")

    def to_dict(self) -> dict:
        return asdict(self)


PPO_PAPER = PPOConfig()
"""The paper's PPO values (Table 3, shared by PPO-FC, -RND, -RNN and SCALAR)."""
PPO_CPU = PPOConfig(num_envs=256, num_steps=64, num_minibatches=4, hidden=256, lr=3e-4)
"""Sized for a 2-core laptop CPU: narrower towers and fewer envs, same algorithm."""
PPO_SMOKE = PPOConfig(
    num_envs=8, num_steps=16, update_epochs=1, num_minibatches=2, hidden=16, lr=3e-4
)
"""A run through the whole pipeline in a minute or two on any CPU (``--preset smoke``):
it learns little. The tests use it, so their runs share compiled programs."""


@dataclass(frozen=True)
class Derived:
    """Sizes computed once from a config and a frame budget."""

    frames_per_update: int
    minibatch_size: int
    num_updates: int
    total_frames: int
    """Frames actually run: num_updates * frames_per_update (>= the request)."""


def derive(config: PPOConfig, total_frames: int) -> Derived:
    """Derive batch sizes and the number of updates; raise ValueError on bad input."""
    if total_frames <= 0:
        raise ValueError(f"frames must be > 0, got {total_frames}")
    for name in ("num_envs", "num_steps", "update_epochs", "num_minibatches", "hidden"):
        if getattr(config, name) <= 0:
            raise ValueError(f"{name} must be > 0, got {getattr(config, name)}")
    frames_per_update = config.num_envs * config.num_steps
    if frames_per_update % config.num_minibatches:
        raise ValueError(
            f"num_envs * num_steps ({frames_per_update}) must divide into "
            f"{config.num_minibatches} minibatches"
        )
    num_updates = -(-total_frames // frames_per_update)
    return Derived(
        frames_per_update=frames_per_update,
        minibatch_size=frames_per_update // config.num_minibatches,
        num_updates=num_updates,
        total_frames=num_updates * frames_per_update,
    )
