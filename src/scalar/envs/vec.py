"""Batched Craftax with cheap resets and episode logging (jittable).

World generation is the expensive part of Craftax: a fresh world costs more than
several steps of an env. Two ways to hand fresh worlds to the envs that finish:

* **Optimistic resets** (Craftax_Baselines; ``reset_reserve=0``): every step
  generates ``num_envs // reset_ratio`` fresh worlds and hands them to the envs that
  just finished. When more envs finish than that, finished envs share worlds (k-th
  finished env gets world k mod pool). Most of these worlds are thrown away: at a
  typical episode length of a few hundred steps, a few envs in a thousand finish
  per step.
* **A reserve of fresh worlds** (the default): a ring of ``num_envs //
  reset_reserve`` worlds generated ahead of need. A batch of ``num_envs //
  reset_ratio`` worlds is generated only on the steps where the ring has room for
  it, so about one world is generated per episode, and a burst of finishes draws
  on the ring. Finished envs take unused worlds in order; only when more finish
  than the ring holds do they share, as above. Every world is an independent
  draw of the generator, so a world that waited in the ring is as fresh as a new
  one. ``ResetReserve`` counts the worlds generated and the resets that shared.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from scalar.envs.craftax import CraftaxEnv, Observed


@struct.dataclass
class ResetReserve:
    """Fresh worlds generated ahead of need: a ring of P slots (see the module doc)."""

    env_state: Any  # Craftax EnvState with leaves (P, ...)
    seen: Any  # Observed of those states, leaves (P, ...)
    head: jnp.ndarray  # () int32: the first unused slot
    count: jnp.ndarray  # () int32: unused worlds, from head on (mod P)
    generated: jnp.ndarray  # () int32: worlds generated since the reset
    shared: jnp.ndarray  # () int32: resets since then that got a world already handed out


@struct.dataclass
class VecEnvState:
    """State of N envs: the Craftax states plus what we derive and log."""

    env_state: Any  # Craftax EnvState with leaves (N, ...)
    obs: jnp.ndarray  # (N, obs_dim) policy observation
    z: jnp.ndarray  # (N, D) symbolic state phi(s)
    episode_return: jnp.ndarray  # (N,) running return of the current episode
    episode_length: jnp.ndarray  # (N,) int32 steps in the current episode
    reserve: ResetReserve | None = None  # None: optimistic resets (no reserve)


RESERVE_COUNTERS = ("worlds_generated", "resets_shared")
"""The keys :func:`reserve_counts` gives metrics: running totals since the envs' reset."""


def reserve_counts(tree) -> dict:
    """``worlds_generated`` and ``resets_shared`` since the reset, summed over the
    reserves in ``tree`` (an env runner, a chain state); empty where it has none."""
    mine = lambda x: isinstance(x, ResetReserve)  # noqa: E731
    nodes = [x for x in jax.tree.leaves(tree, is_leaf=mine) if mine(x)]
    if not nodes:
        return {}
    totals = (sum(n.generated for n in nodes), sum(n.shared for n in nodes))
    return {k: t.astype(jnp.float32) for k, t in zip(RESERVE_COUNTERS, totals)}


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

    def __init__(
        self,
        env: CraftaxEnv,
        num_envs: int,
        reset_ratio: int | None = None,
        reset_reserve: int | None = None,
    ):
        """``reset_ratio``, ``reset_reserve`` None: the env config's (``EnvConfig``)."""
        if num_envs < 1:
            raise ValueError("num_envs must be >= 1")
        self.env = env
        self.num_envs = num_envs
        ratio = reset_ratio or env.config.reset_ratio
        reserve = env.config.reset_reserve if reset_reserve is None else reset_reserve
        self.num_resets = max(1, num_envs // ratio)
        # the ring holds at least two generation batches, or it could never fill up
        self.reserve_size = max(2 * self.num_resets, num_envs // reserve) if reserve else 0

    @property
    def obs_dim(self) -> int:
        return self.env.obs_dim

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    def _key(self) -> tuple:
        return (self.env, self.num_envs, self.num_resets, self.reserve_size)

    def __hash__(self) -> int:
        return hash(self._key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, VecEnv) and self._key() == other._key()

    def _fresh(self, key: jax.Array, count: int):
        base_obs, states = jax.vmap(self.env.reset)(jax.random.split(key, count))
        # Craftax's world generator returns some weakly typed leaves; make them strong
        # so that a reset state has exactly the type of a stepped one (no retrace).
        states = jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), states)
        return states, jax.vmap(self.env.observe)(base_obs, states)

    def reset(self, key: jax.Array) -> VecEnvState:
        reserve = None
        if self.reserve_size:
            key, reserve_key = jax.random.split(key)
            reserve = self.full_reserve(reserve_key)
        states, seen = self._fresh(key, self.num_envs)
        zeros = jnp.zeros((self.num_envs,), jnp.float32)
        return VecEnvState(
            env_state=states,
            obs=seen.obs,
            z=seen.z,
            episode_return=zeros,
            episode_length=jnp.zeros((self.num_envs,), jnp.int32),
            reserve=reserve,
        )

    def full_reserve(self, key: jax.Array) -> ResetReserve:
        """A ring filled with ``reserve_size`` fresh worlds."""
        states, seen = self._fresh(key, self.reserve_size)
        zero, full = jnp.zeros((), jnp.int32), jnp.full((), self.reserve_size, jnp.int32)
        return ResetReserve(states, seen, head=zero, count=full, generated=full, shared=zero)

    def fresh_pool(self, key: jax.Array):
        """(states, seen) of ``num_resets`` fresh worlds."""
        return self._fresh(key, self.num_resets)

    def renew(self, key: jax.Array, reserve: ResetReserve | None, done: jnp.ndarray, stepped):
        """``stepped`` = (states, seen), leaves (N, ...), with the ``done`` rows in fresh
        worlds; returns it and the reserve after (None stays None: optimistic resets)."""
        if reserve is None:
            return merge_resets(done, stepped, self.fresh_pool(key), self.num_resets), None
        size, batch = self.reserve_size, self.num_resets
        reserve = self._refill(key, reserve)
        finished = done.sum(dtype=jnp.int32)
        # the j-th finished env takes slot head + j; past the unused ones, it shares
        avail = jnp.maximum(reserve.count, 1)
        pool = (reserve.env_state, reserve.seen)

        def scatter(_):
            rows = jnp.nonzero(done, size=batch, fill_value=self.num_envs)[0]
            slots = (reserve.head + jnp.arange(batch) % avail) % size
            return jax.tree.map(lambda s, p: s.at[rows].set(p[slots], mode="drop"), stepped, pool)

        def gather(_):
            slots = (reserve.head + reset_slots(done, self.num_envs) % avail) % size

            def pick(s, p):
                mask = done.reshape((self.num_envs,) + (1,) * (s.ndim - 1))
                return jnp.where(mask, p[slots], s)

            return jax.tree.map(pick, stepped, pool)

        out = jax.lax.cond(finished <= batch, scatter, gather, None)
        used = jnp.minimum(finished, reserve.count)
        reserve = reserve.replace(
            head=(reserve.head + used) % size,
            count=reserve.count - used,
            shared=reserve.shared + finished - used,
        )
        return out, reserve

    def _refill(self, key: jax.Array, reserve: ResetReserve) -> ResetReserve:
        """Append a batch of fresh worlds where the ring has room for the whole batch."""
        size, batch = self.reserve_size, self.num_resets

        def generate(r: ResetReserve) -> ResetReserve:
            states, seen = self._fresh(key, batch)
            slots = (r.head + r.count + jnp.arange(batch)) % size
            put = lambda p, x: p.at[slots].set(x)  # noqa: E731
            return r.replace(
                env_state=jax.tree.map(put, r.env_state, states),
                seen=jax.tree.map(put, r.seen, seen),
                count=r.count + batch,
                generated=r.generated + batch,
            )

        return jax.lax.cond(reserve.count + batch <= size, generate, lambda r: r, reserve)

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
        (states, seen), reserve = self.renew(
            reset_key, vstate.reserve, out.done, (out.env_state, out.seen)
        )
        return self.assemble(states, seen, out.info, out.done, reserve), out.info

    @staticmethod
    def assemble(
        states,
        seen: Observed,
        info: StepInfo,
        ended: jnp.ndarray,
        reserve: ResetReserve | None = None,
    ) -> VecEnvState:
        """The next VecEnvState; episode counters restart where ``ended``."""
        return VecEnvState(
            env_state=states,
            obs=seen.obs,
            z=seen.z,
            episode_return=jnp.where(ended, 0.0, info.episode_return),
            episode_length=jnp.where(ended, 0, info.episode_length),
            reserve=reserve,
        )


@functools.cache
def _shared_reset(vec: VecEnv):
    return jax.jit(vec.reset)


def jitted_reset(vec: Any):
    """``jax.jit(vec.reset)``, one for all equal VecEnvs of a process: every learner
    built on the same env and sizes (a resumed or extended run, the tests) reuses its
    trace instead of tracing and lowering Craftax's world generation again. Other
    vectorised envs (the tests' probes) get their own."""
    if isinstance(vec, VecEnv):
        return _shared_reset(vec)
    return jax.jit(vec.reset)


__all__ = [
    "ResetReserve",
    "VecEnv",
    "VecEnvState",
    "StepInfo",
    "Stepped",
    "Observed",
    "merge_resets",
    "replace_rows",
    "RESERVE_COUNTERS",
    "reserve_counts",
    "reset_slots",
    "jitted_reset",
]
