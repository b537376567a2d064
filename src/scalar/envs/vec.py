"""Batched Craftax with optimistic resets and episode logging (jittable).

Optimistic resets (as in Craftax_Baselines): each step generates a small pool of
``num_envs // reset_ratio`` fresh worlds and hands them to the envs that just
finished. World generation is the expensive part of Craftax, so this costs a
sixteenth of auto-resetting every env. When more envs finish than the pool
holds, finished envs share pool worlds (k-th finished env gets world k mod pool).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from scalar.envs.craftax import CraftaxEnv, Observed


@struct.dataclass
class VecEnvState:
    """State of N envs: the Craftax states plus what we derive and log."""

    env_state: Any  # Craftax EnvState with leaves (N, ...)
    obs: jnp.ndarray  # (N, obs_dim) policy observation
    z: jnp.ndarray  # (N, D) symbolic state phi(s)
    episode_return: jnp.ndarray  # (N,) running return of the current episode
    episode_length: jnp.ndarray  # (N,) int32 steps in the current episode


class StepInfo(NamedTuple):
    """Per-step outputs of VecEnv.step; episode fields are valid where ``done``."""

    reward: jnp.ndarray  # (N,)
    done: jnp.ndarray  # (N,) bool
    z_prev: jnp.ndarray  # (N, D) z before the step
    z_next: jnp.ndarray  # (N, D) z after the step, before any reset
    episode_return: jnp.ndarray  # (N,) return of the episode that just ended
    episode_length: jnp.ndarray  # (N,) length of the episode that just ended
    achievements: jnp.ndarray  # (N, A) bool, achievements of the episode that just ended


def reset_slots(done: jnp.ndarray, num_resets: int) -> jnp.ndarray:
    """(N,) pool slot for each env: its rank among finished envs, modulo the pool size."""
    return (jnp.cumsum(done) - 1) % num_resets


def merge_resets(done: jnp.ndarray, stepped, pool, num_resets: int):
    """Replace the finished envs of ``stepped`` (leaves (N, ...)) with ``pool`` worlds.

    When at most ``num_resets`` envs finished (the usual case) only those rows are
    written (a scatter); otherwise every finished env gathers a pool world.
    """
    n = done.shape[0]

    def scatter(_):
        rows = jnp.nonzero(done, size=num_resets, fill_value=n)[0]
        return jax.tree.map(lambda s, p: s.at[rows].set(p, mode="drop"), stepped, pool)

    def gather(_):
        slot = reset_slots(done, num_resets)

        def pick(s, p):
            mask = done.reshape((n,) + (1,) * (s.ndim - 1))
            return jnp.where(mask, p[slot], s)

        return jax.tree.map(pick, stepped, pool)

    return jax.lax.cond(done.sum() <= num_resets, scatter, gather, None)


def replace_rows(mask: jnp.ndarray, target, source, max_rows: int):
    """``target`` with the rows where ``mask`` holds taken from ``source`` (same row index).

    Leaves are (N, ...). Up to ``max_rows`` masked rows are scattered (cheap); more
    fall back to a full select.
    """
    n = mask.shape[0]

    def scatter(_):
        rows = jnp.nonzero(mask, size=max_rows, fill_value=n)[0]
        safe = jnp.minimum(rows, n - 1)
        return jax.tree.map(lambda t, s: t.at[rows].set(s[safe], mode="drop"), target, source)

    def select(_):
        def pick(t, s):
            return jnp.where(mask.reshape((n,) + (1,) * (t.ndim - 1)), s, t)

        return jax.tree.map(pick, target, source)

    return jax.lax.cond(mask.sum() <= max_rows, scatter, select, None)


class Stepped(NamedTuple):
    """All envs advanced one step, before any reset."""

    env_state: Any  # (N, ...) Craftax states
    seen: Observed  # obs (N, obs_dim) and z (N, D) of those states
    reward: jnp.ndarray  # (N,)
    done: jnp.ndarray  # (N,) bool
    info: StepInfo


class VecEnv:
    """N envs stepped together. Hashable (static for jit)."""

    def __init__(self, env: CraftaxEnv, num_envs: int, reset_ratio: int | None = None):
        """``reset_ratio`` None: the env config's (``EnvConfig.reset_ratio``)."""
        if num_envs < 1:
            raise ValueError("num_envs must be >= 1")
        self.env = env
        self.num_envs = num_envs
        ratio = reset_ratio or env.config.reset_ratio
        self.num_resets = max(1, num_envs // ratio)

    @property
    def obs_dim(self) -> int:
        return self.env.obs_dim

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    def __hash__(self) -> int:
        return hash((self.env, self.num_envs, self.num_resets))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, VecEnv) and (
            (self.env, self.num_envs, self.num_resets)
            == (other.env, other.num_envs, other.num_resets)
        )

    def _fresh(self, key: jax.Array, count: int):
        base_obs, states = jax.vmap(self.env.reset)(jax.random.split(key, count))
        # Craftax's world generator returns some weakly typed leaves; make them strong
        # so that a reset state has exactly the type of a stepped one (no retrace).
        states = jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), states)
        return states, jax.vmap(self.env.observe)(base_obs, states)

    def reset(self, key: jax.Array) -> VecEnvState:
        states, seen = self._fresh(key, self.num_envs)
        zeros = jnp.zeros((self.num_envs,), jnp.float32)
        return VecEnvState(
            env_state=states,
            obs=seen.obs,
            z=seen.z,
            episode_return=zeros,
            episode_length=jnp.zeros((self.num_envs,), jnp.int32),
        )

    def fresh_pool(self, key: jax.Array):
        """(states, seen) of ``num_resets`` fresh worlds."""
        return self._fresh(key, self.num_resets)

    def advance(self, key: jax.Array, vstate: VecEnvState, actions: jax.Array) -> Stepped:
        """Step every env once; no resets (callers decide what finished envs become)."""
        keys = jax.random.split(key, self.num_envs)
        base_obs, stepped, reward, done = jax.vmap(self.env.step)(keys, vstate.env_state, actions)
        seen = jax.vmap(self.env.observe)(base_obs, stepped)
        ep_return = vstate.episode_return + reward
        ep_length = vstate.episode_length + 1
        info = StepInfo(
            reward=reward,
            done=done,
            z_prev=vstate.z,
            z_next=seen.z,
            episode_return=ep_return,
            episode_length=ep_length,
            achievements=jax.vmap(self.env.achievements)(stepped),
        )
        return Stepped(stepped, seen, reward, done, info)

    def step(self, key: jax.Array, vstate: VecEnvState, actions: jax.Array):
        """Advance all envs one step; finished envs restart in fresh worlds."""
        step_key, reset_key = jax.random.split(key)
        out = self.advance(step_key, vstate, actions)
        pool = self.fresh_pool(reset_key)
        states, seen = merge_resets(out.done, (out.env_state, out.seen), pool, self.num_resets)
        return self.assemble(states, seen, out.info, out.done), out.info

    @staticmethod
    def assemble(states, seen: Observed, info: StepInfo, ended: jnp.ndarray) -> VecEnvState:
        """The next VecEnvState; episode counters restart where ``ended``."""
        return VecEnvState(
            env_state=states,
            obs=seen.obs,
            z=seen.z,
            episode_return=jnp.where(ended, 0.0, info.episode_return),
            episode_length=jnp.where(ended, 0, info.episode_length),
        )


__all__ = [
    "VecEnv",
    "VecEnvState",
    "StepInfo",
    "Stepped",
    "Observed",
    "merge_resets",
    "replace_rows",
    "reset_slots",
]
