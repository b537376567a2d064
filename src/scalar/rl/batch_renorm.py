"""Batch Renormalization (Ioffe, 2017) as a flax.linen module, for PQN's Q-network.

In training mode a layer normalises with the minibatch's moments and then corrects
towards the running moments::

    r = clip(sigma_B / sigma, 1 / r_max, r_max)      (no gradient)
    d = clip((mu_B - mu) / sigma, -d_max, d_max)      (no gradient)
    y = scale * ((x - mu_B) / sigma_B * r + d) + bias

so training and inference see the same normalisation once the running moments have
settled. For the first ``warmup_steps`` training calls ``r = 1`` and ``d = 0`` (plain
batch norm) while the running moments fill. With ``use_running_average`` the running
moments alone normalise and nothing is updated (acting, evaluation).

Variables: ``params`` (scale, bias) and ``batch_stats`` (mean, var, steps).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class BatchRenorm(nn.Module):
    """Batch Renormalization over all axes but the last (features)."""

    use_running_average: bool = False
    momentum: float = 0.999
    """Running moments: new = momentum * old + (1 - momentum) * batch."""
    epsilon: float = 1e-3
    r_max: float = 3.0
    d_max: float = 5.0
    warmup_steps: int = 1000
    """Training calls with plain batch norm before the renorm corrections apply."""

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        features = x.shape[-1]
        axes = tuple(range(x.ndim - 1))
        mean = self.variable("batch_stats", "mean", jnp.zeros, (features,), jnp.float32)
        var = self.variable("batch_stats", "var", jnp.ones, (features,), jnp.float32)
        steps = self.variable("batch_stats", "steps", jnp.zeros, (), jnp.int32)
        scale = self.param("scale", nn.initializers.ones, (features,))
        bias = self.param("bias", nn.initializers.zeros, (features,))

        if self.use_running_average:
            x_hat = (x - mean.value) * jax.lax.rsqrt(var.value + self.epsilon)
            return x_hat * scale + bias

        batch_mean = x.mean(axes)
        batch_var = jnp.square(x - batch_mean).mean(axes)
        batch_std = jnp.sqrt(batch_var + self.epsilon)
        running_std = jnp.sqrt(var.value + self.epsilon)
        r = jax.lax.stop_gradient(jnp.clip(batch_std / running_std, 1 / self.r_max, self.r_max))
        d = jax.lax.stop_gradient(
            jnp.clip((batch_mean - mean.value) / running_std, -self.d_max, self.d_max)
        )
        warm = steps.value >= self.warmup_steps
        r = jnp.where(warm, r, 1.0)
        d = jnp.where(warm, d, 0.0)
        x_hat = (x - batch_mean) / batch_std * r + d

        if not self.is_initializing():
            m = self.momentum
            mean.value = m * mean.value + (1 - m) * jax.lax.stop_gradient(batch_mean)
            var.value = m * var.value + (1 - m) * jax.lax.stop_gradient(batch_var)
            steps.value = steps.value + 1
        return x_hat * scale + bias
