"""What PQN and PQN-RNN share: the config, Q(lambda) targets, the loss, epsilon-greedy.

PQN (Gallici et al., 2025) is Q-learning without a replay buffer or a target network:
many parallel envs act epsilon-greedily, and the Q-network trains on the rollout it
just collected, stabilised by normalisation layers instead of a target network.
Targets are Peng's Q(lambda) returns,

    G_t = r_t + gamma * (1 - d_t) * [(1 - lambda) * max_a Q(s_{t+1}, a) + lambda * G_{t+1}],

which reduce to the one-step ``r + gamma * (1 - d) * max Q(s')`` at lambda = 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import optax


@dataclass(frozen=True)
class QConfig:
    """PQN hyperparameters (the paper's PQN table, PQN-FC column by default)."""

    num_envs: int = 1024
    """Parallel environments."""
    num_steps: int = 1
    """Steps per env per rollout."""
    update_epochs: int = 1
    """Passes over each rollout."""
    num_minibatches: int = 1
    """Minibatches per epoch."""
    lr: float = 1e-4
    """RAdam learning rate (start of the linear anneal)."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly to zero over the run."""
    gamma: float = 0.99
    """Discount factor."""
    q_lambda: float = 0.0
    """lambda of the Q(lambda) targets (0: one-step targets)."""
    eps_start: float = 0.1
    """Exploration rate at the start."""
    eps_finish: float = 0.005
    """Exploration rate after the decay."""
    eps_decay: float = 0.2
    """Fraction of the run over which epsilon decays linearly."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""
    hidden: int = 1024
    """Width of the Q-network's layers."""
    depth: int = 4
    """Hidden layers of the Q-network's MLP (PQN-RNN: of its encoder)."""
    norm: str = "batch_renorm"
    """Normalisation after each hidden layer: batch_renorm (the paper), layer_norm
    (purejaxql's current Craftax config) or none."""
    norm_input: bool = True
    """Batch-renormalise the raw observation before the first layer."""

    def to_dict(self) -> dict:
        return asdict(self)


NORMS = ("batch_renorm", "layer_norm", "none")


def check_config(config: QConfig) -> None:
    """ValueError naming the first bad field."""
    if config.norm not in NORMS:
        raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {config.norm!r}")
    if not 0.0 <= config.q_lambda <= 1.0:
        raise ValueError(f"q_lambda must be in [0, 1], got {config.q_lambda}")
    for name in ("eps_start", "eps_finish", "eps_decay"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {getattr(config, name)}")
    if config.depth < 1:
        raise ValueError(f"depth must be >= 1, got {config.depth}")


def q_lambda_targets(
    rewards: jnp.ndarray,
    dones: jnp.ndarray,
    next_max_q: jnp.ndarray,
    gamma: float,
    lam: float,
) -> jnp.ndarray:
    """Peng's Q(lambda) returns over a (T, ...) rollout.

    ``next_max_q[t]`` is max_a Q(s_{t+1}, a), the greedy value of the observation that
    followed step t; ``dones[t]`` marks that the episode ended with step t (then
    G_t = r_t). The last step bootstraps from ``next_max_q[T - 1]`` alone.
    """
    not_done = 1.0 - dones.astype(jnp.float32)

    def backward(next_return, inputs):
        reward, mask, next_q = inputs
        blended = (1.0 - lam) * next_q + lam * next_return
        ret = reward + gamma * mask * blended
        return ret, ret

    _, returns = jax.lax.scan(
        backward, next_max_q[-1], (rewards, not_done, next_max_q), reverse=True
    )
    return returns


def td_loss(q_values: jnp.ndarray, actions: jnp.ndarray, targets: jnp.ndarray) -> jnp.ndarray:
    """0.5 * mean squared error of Q(s, a) against (stopped) targets."""
    chosen = jnp.take_along_axis(q_values, actions[..., None], axis=-1)[..., 0]
    return 0.5 * jnp.mean(jnp.square(chosen - jax.lax.stop_gradient(targets)))


def epsilon(config: QConfig, update_step: jnp.ndarray, num_updates) -> jnp.ndarray:
    """Linear decay from ``eps_start`` to ``eps_finish`` over ``eps_decay`` of the updates."""
    span = jnp.maximum(config.eps_decay * num_updates, 1.0)
    frac = jnp.clip(update_step / span, 0.0, 1.0)
    return config.eps_start + frac * (config.eps_finish - config.eps_start)


def epsilon_greedy(key: jax.Array, q_values: jnp.ndarray, eps: jnp.ndarray) -> jnp.ndarray:
    """Greedy actions of ``q_values`` (N, A), replaced by uniform ones with probability eps."""
    explore_key, action_key = jax.random.split(key)
    greedy = jnp.argmax(q_values, axis=-1)
    random = jax.random.randint(action_key, greedy.shape, 0, q_values.shape[-1])
    explore = jax.random.uniform(explore_key, greedy.shape) < eps
    return jnp.where(explore, random, greedy)


def make_q_optimizer(max_grad_norm: float) -> optax.GradientTransformation:
    """Clip by global norm, then RAdam's scaling; the (annealed) lr is applied by the caller."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.scale_by_radam())


QPAPER_FC = QConfig()
"""The paper's PQN-FC values."""
QPAPER_RNN = QConfig(
    num_steps=128,
    update_epochs=4,
    num_minibatches=4,
    lr=3e-4,
    q_lambda=0.5,
    eps_start=1.0,
    eps_decay=0.1,
    max_grad_norm=0.5,
    hidden=512,
    depth=1,
    norm="layer_norm",
)
"""The paper's PQN-RNN values (eps decay and the encoder's LayerNorm from purejaxql)."""
