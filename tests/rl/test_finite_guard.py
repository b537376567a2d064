"""The non-finite guard of every update: a discarded update writes the old values back,
per seed when seeds are vmapped, and the guard's verdict is computed once, not once per
parameter it protects."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from scalar.algos.ppo_fc import PPOFCLearner
from scalar.algos.ppo_trxl import PPOTRXLLearner, TRXLConfig
from scalar.rl.config import PPOConfig
from scalar.rl.skeleton import all_finite, finite_or, keep_if_finite


def _trees(bad: float):
    new = {"w": jnp.full((3, 2), 2.0), "b": jnp.array([1.0, bad]), "n": jnp.int32(5)}
    old = {"w": jnp.zeros((3, 2)), "b": jnp.zeros(2), "n": jnp.int32(4)}
    return new, old


@pytest.mark.parametrize("bad", [1.0, np.nan, np.inf, -np.inf])
def test_finite_or_takes_the_new_tree_only_when_all_of_it_and_the_loss_are_finite(bad):
    new, old = _trees(bad)
    picked, ok = jax.jit(finite_or)(new, old, {"loss": jnp.float32(0.5)})
    want = new if np.isfinite(bad) else old
    assert bool(ok) == bool(np.isfinite(bad))
    jax.tree.map(np.testing.assert_array_equal, picked, want)
    # a non-finite loss alone discards a finite update
    picked, ok = jax.jit(finite_or)(*_trees(1.0), {"loss": jnp.float32(bad)})
    assert bool(ok) == bool(np.isfinite(bad))
    jax.tree.map(np.testing.assert_array_equal, picked, new if np.isfinite(bad) else old)


def test_vmapped_seeds_keep_or_discard_each_their_own_update():
    new = {"w": jnp.stack([jnp.ones(4), jnp.ones(4).at[2].set(jnp.nan), 3 * jnp.ones(4)])}
    old = {"w": jnp.zeros((3, 4))}
    picked, ok = jax.jit(jax.vmap(finite_or))(new, old, jnp.zeros(3))
    np.testing.assert_array_equal(ok, [True, False, True])
    np.testing.assert_array_equal(picked["w"], np.stack([np.ones(4), np.zeros(4), 3 * np.ones(4)]))


@struct.dataclass
class _State:
    params: dict
    opt_state: dict
    step: jnp.ndarray


def test_keep_if_finite_restores_only_the_named_fields():
    old = _State({"w": jnp.zeros(2)}, {"m": jnp.zeros(2)}, jnp.int32(0))
    new = _State({"w": jnp.array([1.0, jnp.nan])}, {"m": jnp.ones(2)}, jnp.int32(1))
    kept, ok = jax.jit(keep_if_finite)(new, old, jnp.float32(0.0))
    assert not bool(ok)
    np.testing.assert_array_equal(kept.params["w"], old.params["w"])
    np.testing.assert_array_equal(kept.opt_state["m"], old.opt_state["m"])
    assert int(kept.step) == 1  # not a guarded field: the new value stays
    good = new.replace(params={"w": jnp.ones(2)})
    kept, ok = jax.jit(keep_if_finite)(good, old, jnp.float32(0.0))
    assert bool(ok) and np.array_equal(kept.params["w"], np.ones(2))
    assert bool(jax.jit(all_finite)((good, jnp.float32(1.0))))


def _is_finite_ops(update, state) -> int:
    hlo = jax.jit(update).lower(state).compile().as_text()
    return len(re.findall(r"= \S+ is-finite\(", hlo))


@pytest.mark.parametrize(
    "algo,seeds", [("ppo-fc", 0), ("ppo-trxl", 0), ("ppo-fc", 2)], ids=["fc", "trxl", "fc-vmap"]
)
def test_the_guard_is_computed_once_not_inlined_into_every_parameter(algo, seeds, context_bandit):
    """A select per parameter leaf, each fed by the guard's chain of ``and``s, let XLA
    copy the whole chain into every select: 65k ``and``s and 5x the compile time of a
    tiny PPO-TRXL update. One reduction over every float decides it once, a conditional
    keeps or discards the update (a select per seed when seeds are vmapped), and the
    optimised program checks each float about once."""
    n = 8
    if algo == "ppo-fc":
        cfg = PPOConfig(num_envs=n, num_steps=4, num_minibatches=2, hidden=16)
        learner = PPOFCLearner(None, cfg, total_frames=n * 4 * 4, vec=context_bandit(n))
    else:
        cfg = TRXLConfig(
            num_envs=n,
            num_steps=4,
            num_minibatches=2,
            hidden=16,
            embed=16,
            num_heads=2,
            memory_len=3,
            window_grad=2,
        )
        learner = PPOTRXLLearner(None, cfg, total_frames=n * 4 * 4, vec=context_bandit(n))
    if seeds:
        state = jax.vmap(learner.init)(jax.random.split(jax.random.PRNGKey(0), seeds))
        update = jax.vmap(learner._update)
    else:
        state, update = learner.init(jax.random.PRNGKey(0)), learner._update
    leaves = [x for x in jax.tree.leaves((state.params, state.opt_state)) if x.dtype.kind == "f"]
    # once per leaf (one reduction in all when vmapped): 2,535 for 252 leaves before
    assert _is_finite_ops(update, state) <= (16 if seeds else len(leaves) + 16)
