"""SCALAR-FC routing agrees with evaluating every expert."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.algos.scalar.moe import (
    MoEConfig,
    apply_moe,
    apply_moe_dense,
    groups_of,
    init_moe,
    put_experts,
    route,
    take_experts,
    tile_rows,
)


def moe(**fields) -> MoEConfig:
    """A MoEConfig with small defaults for what a test does not set."""
    base = dict(max_skills=4, hidden=8, depth=4, shared_layers=1, tile=128)
    base.update(fields)
    base.setdefault("max_active", base["max_skills"])
    return MoEConfig(**base)


@pytest.mark.parametrize("shared", [0, 1, 3])
@pytest.mark.parametrize("active", [1, 3, 8])
def test_routed_output_equals_dense_reference(shared, active):
    cfg = moe(obs_dim=7, num_actions=5, max_skills=8, hidden=16, shared_layers=shared, tile=4)
    params = init_moe(jax.random.PRNGKey(shared), cfg)
    key = jax.random.PRNGKey(active)
    obs = jax.random.normal(key, (37, 7))
    skill = jax.random.randint(jax.random.fold_in(key, 1), (37,), 0, active)
    got = jax.jit(lambda p, o, s: apply_moe(p, o, s, cfg))(params, obs, skill)
    want = apply_moe_dense(params, obs, skill, cfg)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-5, atol=1e-5)


def test_experts_are_independent():
    cfg = moe(obs_dim=3, num_actions=2, max_skills=4, hidden=8, tile=2)
    params = init_moe(jax.random.PRNGKey(0), cfg)
    obs = jnp.ones((6, 3))
    skill = jnp.array([0, 0, 1, 1, 2, 2])
    base = apply_moe(params, obs, skill, cfg)
    bumped = jax.tree.map(lambda x: x, params)
    bumped["experts"][-1]["w"] = params["experts"][-1]["w"].at[1].add(1.0)
    out = apply_moe(bumped, obs, skill, cfg)
    changed = np.abs(np.asarray(out[0] - base[0])).sum(-1) > 0
    assert changed.tolist() == [False, False, True, True, False, False]


def test_route_gives_each_tile_one_expert():
    cfg = moe(obs_dim=1, num_actions=1, max_skills=4, hidden=2, tile=4)
    skill = jnp.array([2, 0, 2, 2, 2, 2, 1, 0])
    slot = np.asarray(route(skill, cfg))
    assert len(set(slot.tolist())) == len(slot)  # no two samples share a row
    expert, first, count = (np.asarray(a) for a in groups_of(skill, cfg))
    tile = tile_rows(len(skill), cfg)
    tiles_of = {int(e): range(int(f), int(f + c)) for e, f, c in zip(expert, first, count) if c}
    for i, s in enumerate(np.asarray(skill)):
        assert slot[i] // tile in tiles_of[int(s)]  # each sample sits in its expert's tiles


def test_gradients_equal_dense_reference():
    cfg = moe(obs_dim=6, num_actions=4, max_skills=5, hidden=8, shared_layers=1, tile=4)
    params = init_moe(jax.random.PRNGKey(0), cfg)
    obs = jax.random.normal(jax.random.PRNGKey(1), (19, 6))
    skill = jax.random.randint(jax.random.PRNGKey(2), (19,), 0, 4)  # expert 4 unused

    def loss(fn):
        def f(p):
            logits, value = fn(p, obs, skill, cfg)
            return (jnp.sin(logits) * jnp.arange(4)).sum() + (value**2).sum()

        return f

    got = jax.grad(loss(apply_moe))(params)
    want = jax.grad(loss(apply_moe_dense))(params)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5), got, want)
    assert float(jnp.abs(got["experts"][0]["w"][4]).sum()) == 0.0  # no gradient to unused


@pytest.mark.parametrize("rows", [1, 2, 3, 5])
def test_batches_of_fewer_tiles_than_a_chunk_route_and_differentiate(rows):
    """A handful of samples (``scalar eval --episodes 1``) is laid out in fewer tiles
    than a multiplication chunk takes; forward and gradients still match the reference."""
    cfg = moe(obs_dim=4, num_actions=3, max_skills=6, hidden=8, max_active=3)
    params = init_moe(jax.random.PRNGKey(rows), cfg)
    obs = jax.random.normal(jax.random.PRNGKey(10 + rows), (rows, 4))
    skill = jnp.arange(rows) % 3
    got = jax.jit(lambda p: apply_moe(p, obs, skill, cfg))(params)
    want = apply_moe_dense(params, obs, skill, cfg)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-5)

    def loss(fn):
        return lambda p: fn(p, obs, skill, cfg)[0].sum() + fn(p, obs, skill, cfg)[1].sum()

    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5),
        jax.grad(loss(apply_moe))(params),
        jax.grad(loss(apply_moe_dense))(params),
    )


@pytest.mark.parametrize("shared", [0, 1])
@pytest.mark.parametrize("rows", [3, 37])
def test_one_owned_expert_among_fixed_ones_matches_the_reference(shared, rows):
    """``apply_moe(..., fixed, own)``: the output is that of the network whose expert
    ``own`` is the trained copy's and the rest ``fixed``'s; gradients reach the trained
    copy's shared layers and its one expert exactly as the reference's, and nothing
    reaches the fixed experts."""
    cfg = moe(obs_dim=6, num_actions=4, max_skills=6, hidden=8, shared_layers=shared, tile=4)
    cfg = MoEConfig(**{**cfg.to_dict(), "max_active": 4})
    fixed = init_moe(jax.random.PRNGKey(0), cfg)
    other = init_moe(jax.random.PRNGKey(1), cfg)
    own = 3
    one = jnp.array([own])
    trained = take_experts(other, one)  # shared layers and expert `own` differ from `fixed`
    obs = jax.random.normal(jax.random.PRNGKey(2), (rows, 6))
    skill = jnp.array([1, 3, 5, 3][:rows] + [(1, 3, 5)[i % 3] for i in range(rows - 4)])
    whole = put_experts(fixed, trained, one)  # the network the pair describes

    def loss(logits, value):
        return (jnp.sin(logits) * jnp.arange(4)).sum() + (value**2).sum()

    def owned(p, f):
        return loss(*apply_moe(p, obs, skill, cfg, fixed=f, own=jnp.int32(own)))

    got = jax.jit(lambda p: apply_moe(p, obs, skill, cfg, fixed=fixed, own=jnp.int32(own)))(trained)
    want = apply_moe_dense(whole, obs, skill, cfg)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-5, atol=1e-5)
    g_trained, g_fixed = jax.jit(jax.grad(owned, argnums=(0, 1)))(trained, fixed)
    g_whole = jax.grad(lambda p: loss(*apply_moe_dense(p, obs, skill, cfg)))(whole)
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5),
        g_trained,
        take_experts(g_whole, one),
    )
    assert all(float(jnp.abs(x).sum()) == 0.0 for x in jax.tree.leaves(g_fixed))
    assert float(jnp.abs(g_whole["experts"][-1]["w"][1]).sum()) > 0  # others had gradients
