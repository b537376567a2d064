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

from scalar.envs.vec import replace_rows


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
    """A jitted ``(state, carry, key, fresh) -> (carry, Trace)`` for ``learner`` (a ScalarLearner);
    ``fresh`` is a traced bool.

    ``carry`` = (chain, memory) is where the recording starts: the learner's
    ``(state.chain, state.memory)`` the first time (``fresh=True`` starts every env on
    a new episode, restoring saved frontiers, and their memories, as training does),
    then the previous recording's end, so executions continue.
    """
    chain_env, net = learner.chain, learner.net

    def restart(state, chain, memory, key):
        key, restart_key = jax.random.split(key)
        chain = chain_env.restart(
            restart_key, chain, state.table, state.plan, state.hyper.reset_prob
        )
        memory = net.empty_memory(chain_env.num_envs)
        if learner.memory_restores:
            n = chain_env.num_envs
            memory = replace_rows(chain.restored, memory, chain.frontier.agent, n)
        return chain, memory, key

    def record(state, carry, key: jax.Array, fresh: jax.Array):
        plan = state.plan
        chain, memory = carry
        memory = net.refresh(state.params, memory)
        if learner.memory_restores:
            agent = net.refresh(state.params, chain.frontier.agent)
            chain = chain.replace(frontier=chain.frontier.replace(agent=agent))
        # ``fresh`` is data, not a static argument: the first round and the rounds that
        # continue it are one program (one compilation, not two)
        chain, memory, key = jax.lax.cond(
            fresh, restart, lambda _, c, m, k: (c, m, k), state, chain, memory, key
        )

        def step(carry, step_key):
            chain_state, memory = carry
            t = learner.transition(state, chain_state, memory, step_key)
            out = Trace(
                z=chain_state.vec.z,
                z_next=t.z_next,
                action=t.action.astype(jnp.int32),
                pointer=jnp.minimum(chain_state.pointer, plan.target_index),
                restored=chain_state.restored,
                finished=t.info.step_done.any(-1),
                done=t.info.done,
            )
            return (t.chain, t.memory), out

        keys = jax.random.split(key, num_steps)
        return jax.lax.scan(step, (chain, memory), keys)

    return jax.jit(record)
