"""Skill-chain environment with Frontier Checkpointing (paper §3.3, Algorithm 2).

Every env runs the same plan: prerequisite skills, then the target skill (the last
step). A pointer per env names the active step; the reward is the active skill's
compiled reward, and when its termination holds the pointer moves to the first
later step whose termination does not already hold. An episode ends on death,
timeout, or when the target succeeds.

Frontier Checkpointing: when a fresh episode first reaches the target step (the
target's preconditions hold), the env saves that state. When an episode ends, the
env restores its saved frontier with probability ``reset_prob``, otherwise it
starts a fresh world through optimistic resets.

An agent with memory (a recurrent state, a transformer's cache) passes that memory
as ``agent`` (any pytree of (N, ...) arrays): it is saved beside the env state and
``ChainInfo.restored_now`` tells the agent which envs to give the saved memory back.

The skill table and the plan are data (traced), so changing either never recompiles.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from scalar.envs.vec import VecEnv, VecEnvState, replace_rows
from scalar.skills.compile import SkillTable, skill_done, skill_reward


@struct.dataclass
class PlanArrays:
    """A plan as fixed-shape data: steps padded to ``max_plan``."""

    skills: jnp.ndarray  # (P,) int32 skill ids (rows of the SkillTable)
    targets: jnp.ndarray  # (P,) float32 count n of each step
    length: jnp.ndarray  # () int32 real steps; step length-1 is the target skill

    @classmethod
    def build(cls, steps: list[tuple[int, float]], max_plan: int) -> PlanArrays:
        if not 1 <= len(steps) <= max_plan:
            raise ValueError(f"a plan needs 1..{max_plan} steps, got {len(steps)}")
        pad = max_plan - len(steps)
        ids = [s for s, _ in steps] + [0] * pad
        ns = [float(n) for _, n in steps] + [0.0] * pad
        return cls(jnp.asarray(ids, jnp.int32), jnp.asarray(ns, jnp.float32), jnp.int32(len(steps)))

    @property
    def target_index(self) -> jnp.ndarray:
        return self.length - 1


@struct.dataclass
class Frontier:
    """Per-env saved frontier states (leaves (N, ...))."""

    env_state: Any
    obs: jnp.ndarray  # (N, obs_dim)
    z: jnp.ndarray  # (N, D)
    valid: jnp.ndarray  # (N,) bool
    agent: Any = ()  # the agent's memory at the saved state (leaves (N, ...)), or ()


@struct.dataclass
class ChainState:
    vec: VecEnvState
    pointer: jnp.ndarray  # (N,) int32 active plan step
    restored: jnp.ndarray  # (N,) bool: the current episode began at the frontier
    frontier: Frontier


class ChainInfo(NamedTuple):
    """Per-step outputs; per-step arrays are (N,), per-plan-step arrays (N, P)."""

    reward: jnp.ndarray
    done: jnp.ndarray  # episode ended (death, timeout, or target success)
    skill: jnp.ndarray  # skill id that acted
    on_target: jnp.ndarray  # the target skill acted
    success: jnp.ndarray  # the target skill succeeded this step
    reached_end: jnp.ndarray  # an episode that had reached the target (or succeeded) ended
    restored_now: jnp.ndarray  # the env now continues from its saved frontier
    saved: jnp.ndarray  # the env saved its frontier this step
    step_done: jnp.ndarray  # (N, P) plan step completed this step
    step_failed: jnp.ndarray  # (N, P) episode ended while this plan step was active
    episode_return: jnp.ndarray
    episode_length: jnp.ndarray
    achievements: jnp.ndarray  # (N, A) of the episode that ended


def first_open_step(table: SkillTable, plan: PlanArrays, z: jnp.ndarray, start: jnp.ndarray):
    """First plan index >= start whose termination does not hold in z (length if none)."""
    steps = jnp.arange(plan.skills.shape[0])
    done = jax.vmap(lambda s, n: skill_done(table, s, z, n))(plan.skills, plan.targets)
    open_ = (steps >= start) & (steps < plan.length) & ~done
    return jnp.where(open_.any(), jnp.argmax(open_), plan.length).astype(jnp.int32)


class ChainEnv:
    """Batched skill-chain env over a VecEnv. Hashable (static for jit)."""

    def __init__(self, vec: VecEnv, max_plan: int = 16):
        self.vec = vec
        self.max_plan = max_plan
        self.num_envs = vec.num_envs
        self.obs_dim = vec.obs_dim
        self.num_actions = vec.num_actions

    def __hash__(self) -> int:
        return hash((self.vec, self.max_plan))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ChainEnv) and (self.vec, self.max_plan) == (
            other.vec,
            other.max_plan,
        )

    def _pointers(self, table, plan, z, start):
        return jax.vmap(lambda zi, si: first_open_step(table, plan, zi, si))(z, start)

    def reset(
        self, key: jax.Array, table: SkillTable, plan: PlanArrays, agent: Any = ()
    ) -> ChainState:
        """Fresh worlds; ``agent`` is the agent's fresh memory (the frontier's template)."""
        vstate = self.vec.reset(key)
        n = self.num_envs
        zeros = jnp.zeros((n,), jnp.int32)
        return ChainState(
            vec=vstate,
            pointer=self._pointers(table, plan, vstate.z, zeros),
            restored=jnp.zeros((n,), bool),
            frontier=Frontier(vstate.env_state, vstate.obs, vstate.z, jnp.zeros((n,), bool), agent),
        )

    def restart(
        self, key, state: ChainState, table: SkillTable, plan: PlanArrays, reset_prob: jnp.ndarray
    ) -> ChainState:
        """Every env begins a new episode, as at an episode end: its saved frontier with
        probability ``reset_prob``, else a fresh world. Saved frontiers are kept.

        Recordings start here, so every execution they hold has a known start.
        """
        reset_key, coin_key = jax.random.split(key)
        front = state.frontier
        fresh = self.reset(reset_key, table, plan, front.agent)
        restore = front.valid & (jax.random.uniform(coin_key, (self.num_envs,)) < reset_prob)
        vec = fresh.vec.replace(
            env_state=jax.tree.map(
                lambda f, s: jnp.where(restore.reshape((-1,) + (1,) * (f.ndim - 1)), s, f),
                fresh.vec.env_state,
                front.env_state,
            ),
            obs=jnp.where(restore[:, None], front.obs, fresh.vec.obs),
            z=jnp.where(restore[:, None], front.z, fresh.vec.z),
        )
        return ChainState(
            vec=vec,
            pointer=jnp.where(restore, plan.target_index, fresh.pointer),
            restored=restore,
            frontier=front,
        )

    def active_skill(self, state: ChainState, plan: PlanArrays) -> jnp.ndarray:
        index = jnp.minimum(state.pointer, plan.length - 1)
        return plan.skills[index]

    def step(
        self,
        key,
        state: ChainState,
        actions,
        table: SkillTable,
        plan: PlanArrays,
        reset_prob: jnp.ndarray,
        agent: Any = (),
    ):
        """One step of every env; returns (ChainState, ChainInfo)."""
        new_state, info, _ = self.step_observed(key, state, actions, table, plan, reset_prob, agent)
        return new_state, info

    def step_observed(
        self,
        key,
        state: ChainState,
        actions,
        table: SkillTable,
        plan: PlanArrays,
        reset_prob: jnp.ndarray,
        agent: Any = (),
    ):
        """``step``, also returning z after the step and before any reset: (N, D).

        Trajectory recording needs it: the z of a finished episode's last step.
        ``agent`` is the agent's memory after this step (before any episode reset);
        where the frontier is reached it is saved with the env state.
        """
        step_key, pool_key, coin_key = jax.random.split(key, 3)
        target = plan.target_index
        ptr = jnp.minimum(state.pointer, target)
        skill = plan.skills[ptr]
        n_of = plan.targets[ptr]
        out = self.vec.advance(step_key, state.vec, actions)
        z_prev, z_next = state.vec.z, out.seen.z
        reward = jax.vmap(lambda s, zp, zn, n: skill_reward(table, s, zp, zn, n))(
            skill, z_prev, z_next, n_of
        )
        finished_step = jax.vmap(lambda s, zn, n: skill_done(table, s, zn, n))(skill, z_next, n_of)
        new_ptr = jnp.where(finished_step, self._pointers(table, plan, z_next, ptr + 1), ptr)
        success = finished_step & (new_ptr >= plan.length)  # the target is done (maybe skipped to)
        done = out.done | success
        # Frontier: a fresh episode that has just reached the target step saves its state.
        reached = (new_ptr == target) & (ptr < target) & ~state.restored & ~done
        frontier = replace_rows(
            reached,
            state.frontier,
            Frontier(out.env_state, out.seen.obs, out.seen.z, jnp.ones_like(reached), agent),
            self.vec.num_resets,
        )
        # Episode ends: restore the frontier with probability reset_prob, else a fresh world.
        coin = jax.random.uniform(coin_key, (self.num_envs,)) < reset_prob
        restore = done & frontier.valid & coin
        fresh = done & ~restore
        (states, seen), reserve = self.vec.renew(
            pool_key, state.vec.reserve, fresh, (out.env_state, out.seen)
        )
        saved = (frontier.env_state, type(seen)(frontier.obs, frontier.z))
        states, seen = replace_rows(restore, (states, seen), saved, self.vec.num_resets)
        fresh_ptr = self._pointers(table, plan, seen.z, jnp.zeros_like(ptr))
        pointer = jnp.where(fresh, fresh_ptr, jnp.where(restore, target, new_ptr))
        onehot = jax.nn.one_hot(ptr, self.max_plan, dtype=bool)
        vinfo = out.info._replace(episode_return=state.vec.episode_return + reward)
        info = ChainInfo(
            reward=reward,
            done=done,
            skill=skill,
            on_target=ptr == target,
            success=success,
            # a success skipped to from an earlier step is an attempt too, so that
            # successes never outnumber attempts (the graduation rate stays a rate)
            reached_end=done & ((ptr == target) | success),
            restored_now=restore,
            saved=reached,
            step_done=onehot & finished_step[:, None],
            step_failed=onehot & (done & ~finished_step)[:, None],
            episode_return=vinfo.episode_return,
            episode_length=vinfo.episode_length,
            achievements=vinfo.achievements,
        )
        new_state = ChainState(
            vec=self.vec.assemble(states, seen, vinfo, done, reserve),
            pointer=pointer,
            restored=jnp.where(done, restore, state.restored),
            frontier=frontier,
        )
        return new_state, info, z_next
