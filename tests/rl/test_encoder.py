"""The structured first layer: the layout it assumes holds on real observations of both
games, and it equals the dense layer there, in output and in gradient."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.rl.encoder import (
    LAYOUTS,
    ObsDense,
    ObsLayout,
    layout_problems,
    structured_matmul,
)


@pytest.fixture(scope="module", params=["classic", "craftax"])
def game(request):
    """(name, env, observations of fresh worlds): the session's compiled reset and
    observe, so that this module compiles nothing of its own."""
    name = request.param
    env = request.getfixturevalue(f"{name}_env")
    reset = request.getfixturevalue(f"{name}_reset")
    observe = request.getfixturevalue(f"{name}_observe")
    obs = [observe(*reset(key)).obs for key in jax.random.split(jax.random.PRNGKey(0), 24)]
    return name, env, np.stack([np.asarray(o) for o in obs])


def test_the_layout_holds_on_real_observations(game):
    name, env, obs = game
    layout = LAYOUTS[name]
    assert env.base_obs_dim == layout.base_dim
    assert layout.map_dim < layout.base_dim
    # Classic's block channels are exactly one-hot; Craftax's are zero where it is dark
    assert layout_problems(layout, obs, exactly_one=name == "classic") == []


def test_a_changed_layout_is_caught(game):
    """Had Craftax put the mob channels first, or grown a channel, the check says so."""
    name, _, obs = game
    layout = LAYOUTS[name]
    shifted = ObsLayout(name, layout.cells, layout.channels, ((3, 17),), layout.base_dim)
    assert layout_problems(shifted, obs, exactly_one=True)
    wider = ObsLayout(name, layout.cells, layout.channels + 1, layout.groups, layout.base_dim)
    assert layout_problems(wider, obs, exactly_one=True)


def test_structured_product_equals_the_dense_one(game):
    name, _, obs = game
    layout = LAYOUTS[name]
    x = jnp.asarray(obs)
    kernel = jax.random.normal(jax.random.PRNGKey(1), (x.shape[1], 32)) * 0.05
    weights = jax.random.normal(jax.random.PRNGKey(2), (x.shape[0], 32))
    np.testing.assert_allclose(structured_matmul(x, kernel, layout), x @ kernel, atol=1e-5)

    def loss(product):
        return lambda k: (jnp.tanh(product(x, k)) * weights).sum()

    dense_grad = jax.grad(loss(lambda x, k: x @ k))(kernel)
    scale = float(jnp.abs(dense_grad).max())
    grad = jax.jit(jax.grad(loss(lambda x, k: structured_matmul(x, k, layout))))(kernel)
    np.testing.assert_allclose(grad, dense_grad, atol=1e-5 * scale)
    # leading axes (time, envs) are kept
    seq = x[:12].reshape(3, 4, -1)
    np.testing.assert_allclose(structured_matmul(seq, kernel, layout), seq @ kernel, atol=1e-5)
    seq_grad = jax.grad(lambda k: structured_matmul(seq, k, layout).sum())(kernel)
    np.testing.assert_allclose(seq_grad, jax.grad(lambda k: (seq @ k).sum())(kernel), atol=1e-4)


def test_obs_dense_has_dense_parameters_and_output():
    layout = LAYOUTS["classic"]
    rng = np.random.default_rng(0)
    blocks = np.eye(17, dtype=np.float32)[rng.integers(0, 17, (8, layout.cells))]
    mobs = (rng.random((8, layout.cells, 4)) < 0.1).astype(np.float32)
    rest = rng.random((8, layout.base_dim - layout.map_dim + 126)).astype(np.float32)
    x = jnp.asarray(np.concatenate([np.concatenate([blocks, mobs], -1).reshape(8, -1), rest], -1))
    dense = nn.Dense(16, bias_init=nn.initializers.normal())
    params = dense.init(jax.random.PRNGKey(0), x)
    structured = ObsDense(16, layout)
    assert jax.tree.map(jnp.shape, structured.init(jax.random.PRNGKey(0), x)) == jax.tree.map(
        jnp.shape, params
    )
    np.testing.assert_allclose(structured.apply(params, x), dense.apply(params, x), atol=1e-5)


def test_every_network_over_observations_is_unchanged_by_the_layout(game):
    """PPO-FC's towers and SCALAR-FC's shared layer give the same outputs and gradients
    with the structured first layer as with the dense one, on the same parameters."""
    from scalar.algos.scalar.moe import MoEConfig, apply_moe, init_moe
    from scalar.rl.networks import ActorCritic, ActorCriticConfig

    name, env, obs = game
    x = jnp.asarray(obs)
    cfg = ActorCriticConfig(env.obs_dim, env.num_actions, hidden=32, depth=2)
    dense_net = ActorCritic.from_config(cfg)
    structured_net = ActorCritic.from_config(
        ActorCriticConfig(**(cfg.to_dict() | {"layout": name}))
    )
    params = dense_net.init(jax.random.PRNGKey(0), x)
    for a, b in zip(dense_net.apply(params, x), structured_net.apply(params, x), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5)

    def value_loss(net):
        return jax.grad(lambda p: net.apply(p, x)[1].sum())(params)

    for a, b in zip(
        jax.tree.leaves(value_loss(dense_net)), jax.tree.leaves(value_loss(structured_net))
    ):
        np.testing.assert_allclose(a, b, atol=1e-4 * (1 + float(jnp.abs(a).max())))

    moe = MoEConfig(env.obs_dim, env.num_actions, 4, 32, 3, 1, 8, 2)
    skill = jnp.arange(x.shape[0]) % 2
    moe_params = init_moe(jax.random.PRNGKey(1), moe)
    with_layout = MoEConfig(**(moe.to_dict() | {"layout": name}))
    for a, b in zip(
        apply_moe(moe_params, x, skill, moe), apply_moe(moe_params, x, skill, with_layout)
    ):
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_the_recurrent_baseline_is_unchanged_by_the_layout(game):
    from scalar.algos.ppo_rnn import RecurrentActorCritic, RecurrentConfig

    name, env, obs = game
    seq = jnp.asarray(obs[:12]).reshape(3, 4, -1)
    first = jnp.zeros((3, 4), bool).at[0].set(True)
    cfg = RecurrentConfig(env.obs_dim, env.num_actions, hidden=16)
    dense_net = RecurrentActorCritic.from_config(cfg)
    structured_net = RecurrentActorCritic.from_config(
        RecurrentConfig(**(cfg.to_dict() | {"layout": name}))
    )
    carry = jnp.zeros((4, 16))
    params = dense_net.init(jax.random.PRNGKey(0), carry, seq, first)
    assert jax.tree.map(
        jnp.shape, structured_net.init(jax.random.PRNGKey(0), carry, seq, first)
    ) == (jax.tree.map(jnp.shape, params))
    for a, b in zip(
        dense_net.apply(params, carry, seq, first), structured_net.apply(params, carry, seq, first)
    ):
        np.testing.assert_allclose(a, b, atol=1e-5)
