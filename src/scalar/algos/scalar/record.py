"""Recording rollouts for trajectory analysis (§3.4): the policy in training, step by step.

A recorder runs the learner's current policy on its skill chain (same plan, same
Frontier Checkpointing) and returns per-step arrays instead of training on them:
z before and after each step, the action, the active plan step and the episode
flags. Host code (:mod:`scalar.analysis.recordings`) cuts these into executions. The
learner's own state is not touched; a recording compiles once per run, apart from
the train step.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from scalar.algos.scalar.chain import ChainState
from scalar.rl.skeleton import sample_action


class Trace(NamedTuple):
    """A recorded rollout; every field is (T, N) or (T, N, D)."""

    z: jnp.ndarray  # (T, N, D) before the step
    z_next: jnp.ndarray  # (T, N, D) after the step, before any reset
    action: jnp.ndarray  # (T, N) int32
    pointer: jnp.ndarray  # (T, N) int32 plan step that acted
    restored: jnp.ndarray  # (T, N) bool: the episode began at a saved frontier
    finished: jnp.ndarray  # (T, N) bool: the acting step's termination now holds
    done: jnp.ndarray  # (T, N) bool: the episode ended (death, timeout, target success)


def make_recorder(learner, num_steps: int):
    """A jitted ``(state, chain, key, fresh) -> (chain, Trace)`` for ``learner`` (a ScalarLearner).

    ``chain`` is where the recording starts: the learner's ``state.chain`` the first
    time (``fresh=True`` starts every env on a new episode, restoring saved frontiers as
    training does), then the previous recording's end, so executions continue.
    """
    chain_env = learner.chain

    def record(state, chain: ChainState, key: jax.Array, fresh: bool):
        plan, table = state.plan, state.table
        if fresh:
            key, restart_key = jax.random.split(key)
            chain = chain_env.restart(restart_key, chain, table, plan, state.hyper.reset_prob)

        def step(chain_state: ChainState, step_key):
            act_key, env_key = jax.random.split(step_key)
            target = plan.target_index
            pointer = jnp.minimum(chain_state.pointer, target)
            skill = plan.skills[pointer]
            obs = chain_state.vec.obs
            logits, _ = learner.apply(state.params, obs, skill)
            action, _ = sample_action(act_key, logits)
            nxt, info, z_next = chain_env.step_observed(
                env_key, chain_state, action, table, plan, state.hyper.reset_prob
            )
            out = Trace(
                z=chain_state.vec.z,
                z_next=z_next,
                action=action.astype(jnp.int32),
                pointer=pointer,
                restored=chain_state.restored,
                finished=info.step_done.any(-1),
                done=info.done,
            )
            return nxt, out

        keys = jax.random.split(key, num_steps)
        return jax.lax.scan(step, chain, keys)

    return jax.jit(record, static_argnums=3)
