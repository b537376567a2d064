"""Skill-chain env: pointer advance, target success, Frontier Checkpointing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scalar_tasks import pickaxe_task

from scalar.algos.scalar.chain import ChainEnv
from scalar.envs.vec import VecEnv


@pytest.fixture(scope="module")
def chain(classic_env):
    table, plan = pickaxe_task(classic_env, max_skills=32, max_plan=4)
    env = ChainEnv(VecEnv(classic_env, num_envs=4, reset_ratio=2), max_plan=4)
    return env, table, plan, jax.jit(env.reset), jax.jit(env.step)


def _edit(state, env_ids, **inventory):
    inv = state.vec.env_state.inventory
    for name, value in inventory.items():
        inv = inv.replace(**{name: getattr(inv, name).at[jnp.array(env_ids)].set(value)})
    return state.replace(
        vec=state.vec.replace(env_state=state.vec.env_state.replace(inventory=inv))
    )


def test_pointer_frontier_and_restore(chain):
    env, table, plan, reset, step = chain
    noop = jnp.zeros(4, jnp.int32)
    state = reset(jax.random.PRNGKey(0), table, plan)
    assert state.pointer.tolist() == [0, 0, 0, 0]
    # env 0 gets its 2 wood: Collect Wood is done, the pointer moves to the target
    state, info = step(jax.random.PRNGKey(1), _edit(state, [0], wood=2), noop, table, plan, 1.0)
    assert state.pointer.tolist() == [1, 0, 0, 0]
    assert info.step_done[0].tolist() == [True, False, False, False]
    assert float(info.reward[0]) > 0 and not info.done[0]
    assert state.frontier.valid.tolist() == [True, False, False, False]
    assert int(state.frontier.env_state.inventory.wood[0]) == 2
    # env 0 makes the pickaxe: target success ends the episode; with reset_prob 1 the
    # frontier (2 wood, no pickaxe, on the target step) comes back
    edited = _edit(state, [0], wood_pickaxe=1)
    dead = edited.vec.env_state.player_health.at[1].set(0)
    edited = edited.replace(
        vec=edited.vec.replace(env_state=edited.vec.env_state.replace(player_health=dead))
    )
    state, info = step(jax.random.PRNGKey(2), edited, noop, table, plan, 1.0)
    assert info.success.tolist() == [True, False, False, False]
    assert info.done.tolist() == [True, True, False, False]
    assert info.on_target.tolist() == [True, False, False, False]
    assert info.reached_end.tolist() == [True, False, False, False]
    assert info.step_failed[1].tolist() == [True, False, False, False]
    vs = state.vec.env_state
    assert int(vs.inventory.wood[0]) == 2 and int(vs.inventory.wood_pickaxe[0]) == 0
    assert state.pointer.tolist()[0] == 1 and bool(state.restored[0])
    # env 1 had no frontier: fresh world, pointer back at the first step
    assert int(vs.timestep[1]) == 0 and state.pointer.tolist()[1] == 0
    assert not bool(state.restored[1])
    np.testing.assert_allclose(state.vec.z[0], state.frontier.z[0])


def test_reset_prob_zero_never_restores(chain):
    env, table, plan, reset, step = chain
    noop = jnp.zeros(4, jnp.int32)
    state = reset(jax.random.PRNGKey(0), table, plan)
    state, _ = step(
        jax.random.PRNGKey(1), _edit(state, [0, 1, 2, 3], wood=2), noop, table, plan, 0.0
    )
    assert state.frontier.valid.all()
    state, info = step(
        jax.random.PRNGKey(2), _edit(state, [0, 1, 2, 3], wood_pickaxe=1), noop, table, plan, 0.0
    )
    assert info.success.all()
    assert (state.vec.env_state.timestep == 0).all() and not state.restored.any()
    assert state.pointer.tolist() == [0, 0, 0, 0]


def test_already_satisfied_steps_are_skipped(chain):
    env, table, plan, reset, step = chain
    state = reset(jax.random.PRNGKey(0), table, plan)
    state = _edit(state, [2], wood=3, wood_pickaxe=1)
    state, info = step(jax.random.PRNGKey(1), state, jnp.zeros(4, jnp.int32), table, plan, 1.0)
    assert bool(info.success[2]) and bool(info.done[2])
    # it is an attempt of the target as well: successes never outnumber attempts
    assert bool(info.reached_end[2]) and not bool(info.on_target[2])
    assert (info.reached_end | ~info.success).all()
