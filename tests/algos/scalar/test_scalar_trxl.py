"""SCALAR-TRXL on real Craftax: Frontier Checkpointing carries the transformer's memory,
and training recomputes exactly what acting computed, restores included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scalar_tasks import pickaxe_task

from scalar.algos.ppo_trxl import TRXLConfig
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.moe import active_experts, take_experts
from scalar.algos.scalar.record import make_recorder
from scalar.algos.scalar.trxl import ScalarTRXLLearner, SkillSteps, _lost
from scalar.rl.ppo import Batch, categorical_log_prob, ppo_loss
from scalar.rl.transformer_xl import chunk_distances, restore_windows

T, G, M, N = 8, 4, 3, 4


def _learner(env, memory_restores=True, train_experts="plan", **ppo):
    cfg = TRXLConfig(
        **{
            "num_envs": N,
            "num_steps": T,
            "num_minibatches": 2,
            "update_epochs": 1,
            "hidden": 16,
            "embed": 16,
            "num_heads": 2,
            "num_layers": 2,
            "memory_len": M,
            "window_grad": G,
            **ppo,
        }
    )
    scalar = ScalarConfig(
        max_skills=24,
        max_plan=4,
        depth=2,
        shared_layers=0,
        tile=8,
        backbone="trxl",
        train_experts=train_experts,
    )
    return ScalarTRXLLearner(env, cfg, scalar, N * T * 4, memory_restores=memory_restores)


@pytest.fixture(scope="module")
def task(classic_env):
    return pickaxe_task(classic_env, max_skills=24, max_plan=4)


def _edit(chain, envs, wood=None, kill=False):
    es = chain.vec.env_state
    idx = jnp.array(envs)
    if wood is not None:
        es = es.replace(inventory=es.inventory.replace(wood=es.inventory.wood.at[idx].set(wood)))
    if kill:
        es = es.replace(player_health=es.player_health.at[idx].set(0))
    return chain.replace(vec=chain.vec.replace(env_state=es))


# per step: (envs given 2 wood: they reach the frontier, envs killed: their episode ends)
EVENTS = {
    0: ([1], []),
    1: ([0], []),
    2: ([], [1]),  # env 1 restores at step 2: its restored episode runs on into chunk 1
    3: ([], [0]),  # env 0 restores at the chunk's end: chunk 1 starts on the saved memory
    5: ([], [3, 1]),  # env 3 had no frontier (fresh world); env 1 restores again
}


def _rollout(learner, state, events=EVENTS):
    """What ``collect`` does, one step at a time, with edits between steps."""
    net = learner.net
    chain = state.chain
    if learner.memory_restores:
        agent = net.refresh(state.params, chain.frontier.agent)
        chain = chain.replace(frontier=chain.frontier.replace(agent=agent))
    state = state.replace(chain=chain, memory=net.refresh(state.params, state.memory))
    start = state.memory.cache
    runner = learner.runner_of(state)
    step = jax.jit(learner.step)
    data, infos, frontiers = [], [], []
    for t in range(T):
        wood, kill = events.get(t, ([], []))
        if wood:
            runner = runner.replace(chain=_edit(runner.chain, wood, wood=2))
        if kill:
            runner = runner.replace(chain=_edit(runner.chain, kill, kill=True))
        runner, d, info = step(state, runner, jax.random.PRNGKey(100 + t))
        data.append(d)
        infos.append(info)
        if (t + 1) % G == 0 and learner.memory_restores:
            frontiers.append(runner.chain.frontier.agent.cache)
    stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
    frontiers = jnp.stack(frontiers) if frontiers else ()
    return state, stack(data), stack(infos), start, frontiers, runner


def test_restored_memory_is_the_saved_one_and_training_recomputes_acting(classic_env, task):
    table, plan = task
    learner = _learner(classic_env)
    state = learner.init(jax.random.PRNGKey(0), table, plan, reset_prob=1.0)
    state, data, info, start, frontiers, runner = _rollout(learner, state)
    restored = np.asarray(info.restored_now)
    assert restored[2, 1] and restored[3, 0] and restored[5, 1] and not restored[5, 3]
    assert np.asarray(info.saved)[0, 1] and np.asarray(info.saved)[1, 0]
    rec = data.extras
    count = np.asarray(rec.count)
    # a restored env acts on the memory saved with its frontier: env 0 saved after its
    # 2nd step (2 steps in memory) and restored at step 3, so step 4 sees 2 steps;
    # env 1 saved after its first step
    assert count[4, 0] == 2 and count[5, 0] == 3
    assert count[3, 1] == 1 and count[4, 1] == 2 and count[6, 1] == 1
    assert count[6, 3] == 0  # env 3 died at step 5 with no frontier: a fresh world
    assert np.asarray(rec.restart)[[3, 4, 6], [1, 0, 1]].all()
    np.testing.assert_array_equal(
        np.asarray(runner.chain.frontier.agent.cache[0]), np.asarray(frontiers[-1][0])
    )
    # training's chunk layout reproduces every step's acting window
    active = active_experts(state.plan, learner.network_config)
    local = jnp.searchsorted(active, rec.skill).astype(jnp.int32)
    zeros = jnp.zeros_like(data.rewards)
    ppo = Batch(data.obs, data.actions, data.log_probs, data.values, zeros, zeros)
    steps = SkillSteps(ppo, local, rec)
    compact = take_experts(state.params, active)
    logits, values, kept = learner.forward(
        state, compact, steps, (start, jnp.swapaxes(frontiers, 0, 1))
    )
    assert bool(kept.all())
    np.testing.assert_allclose(
        categorical_log_prob(logits, data.actions), data.log_probs, atol=2e-5
    )
    np.testing.assert_allclose(values, data.values, atol=2e-5)


def test_without_memory_restores_a_restored_env_starts_with_an_empty_memory(classic_env, task):
    table, plan = task
    learner = _learner(classic_env, memory_restores=False)
    state = learner.init(jax.random.PRNGKey(0), table, plan, reset_prob=1.0)
    state, data, info, start, _, _ = _rollout(learner, state)
    assert np.asarray(info.restored_now)[3, 0]
    count = np.asarray(data.extras.count)
    assert count[4, 0] == 0 and count[5, 0] == 1
    active = active_experts(state.plan, learner.network_config)
    local = jnp.searchsorted(active, data.extras.skill).astype(jnp.int32)
    zeros = jnp.zeros_like(data.rewards)
    ppo = Batch(data.obs, data.actions, data.log_probs, data.values, zeros, zeros)
    logits, values, _ = learner.forward(
        state, take_experts(state.params, active), SkillSteps(ppo, local, data.extras), (start, ())
    )
    np.testing.assert_allclose(
        categorical_log_prob(logits, data.actions), data.log_probs, atol=2e-5
    )


def test_update_compiles_once_and_records_with_memory(classic_env, task):
    table, plan = task
    learner = _learner(classic_env)
    state = learner.init(jax.random.PRNGKey(1), table, plan, reset_prob=0.9)
    for _ in range(3):
        state, metrics = learner.update(state)
    state = learner.set_task(state, table, plan)
    state, metrics = learner.update(state)
    assert learner.trace_count == 1
    m = jax.device_get(metrics)
    assert np.isfinite(m["loss"]["total"]) and 0.0 <= m["masked_frac"] <= 1.0
    record = make_recorder(learner, 16)
    (chain, memory), trace = record(state, (state.chain, state.memory), jax.random.PRNGKey(2), True)
    assert trace.action.shape == (16, N) and memory.count.shape == (N,)
    # a round that continues the last one is the same program (``fresh`` is data)
    _, again = record(state, (chain, memory), jax.random.PRNGKey(3), False)
    assert record._cache_size() == 1
    # it continues the episodes: an env that did not end starts where it stopped
    going = ~np.asarray(trace.done[-1])
    assert going.any()
    np.testing.assert_array_equal(
        np.asarray(again.z[0])[going], np.asarray(trace.z_next[-1])[going]
    )


def test_restore_windows_without_restarts_are_the_plain_layout():
    count = jnp.array(np.random.default_rng(0).integers(0, M + 1, (N, T)), jnp.int32)
    visible, distances = restore_windows(count, jnp.zeros((N, T), bool), G, M)
    plain = chunk_distances(M, G)  # (G, M + G)
    assert not bool(visible[..., :M].any())  # no restored memory is visible
    np.testing.assert_array_equal(
        np.asarray(distances[..., M:]), np.broadcast_to(plain, (T // G, N, G, M + G))
    )
    counts = np.swapaxes(np.asarray(count).reshape(N, T // G, G), 0, 1)
    expected = (plain >= 0) & (plain <= counts[..., None])
    np.testing.assert_array_equal(np.asarray(visible[..., M:]), expected)


def test_only_steps_whose_frontier_was_overwritten_in_their_chunk_are_left_out():
    # env 0: restarted at step 1, frontier saved again at step 3 (same chunk: lost);
    # env 1: restarted at step 1, saved at step 5 (next chunk: kept)
    restart = np.zeros((2, T), bool)
    restart[:, 1] = True
    restored = np.zeros((2, T), bool)
    restored[:, 1:3] = True
    saved = np.zeros((2, T), bool)
    saved[0, 3] = saved[1, 5] = True
    lost = np.asarray(_lost(jnp.array(restart), jnp.array(restored), jnp.array(saved), G))
    assert lost[0].tolist() == [False, True, True, False, False, False, False, False]
    assert not lost[1].any()


def test_ppo_loss_mask_leaves_samples_out():
    rng = np.random.default_rng(0)
    b = 16
    logits = jnp.array(rng.normal(size=(b, 5)), jnp.float32)
    values = jnp.array(rng.normal(size=b), jnp.float32)
    batch = Batch(
        jnp.zeros((b, 3)),
        jnp.array(rng.integers(0, 5, b)),
        jnp.array(rng.normal(size=b) - 1.6, jnp.float32),
        jnp.array(rng.normal(size=b), jnp.float32),
        jnp.array(rng.normal(size=b), jnp.float32),
        jnp.array(rng.normal(size=b), jnp.float32),
    )
    full, _ = ppo_loss(logits, values, batch, 0.2, 0.5, 0.01)
    ones, _ = ppo_loss(logits, values, batch, 0.2, 0.5, 0.01, jnp.ones(b, bool))
    np.testing.assert_allclose(full, ones, rtol=1e-6)
    mask = jnp.arange(b) < 10
    kept, _ = ppo_loss(logits, values, batch, 0.2, 0.5, 0.01, mask)
    head = jax.tree.map(lambda x: x[:10], batch)
    np.testing.assert_allclose(
        kept, ppo_loss(logits[:10], values[:10], head, 0.2, 0.5, 0.01)[0], rtol=1e-5
    )


def test_training_the_target_alone_fixes_the_prerequisites_heads(classic_env, task):
    """SCALAR-TRXL with ``train_experts="target"``: the transformer learns from every
    step, the target's heads change, the prerequisite's heads stay bit-equal."""
    table, plan = task
    learner = _learner(classic_env, train_experts="target")
    state = learner.init(jax.random.PRNGKey(1), table, plan, reset_prob=0.0)
    half = jnp.arange(N, dtype=jnp.int32) % 2  # half the envs on each step
    state = state.replace(chain=state.chain.replace(pointer=half))
    before = jax.device_get(state.params)
    state, metrics = learner.update(state)
    after = jax.device_get(state.params)
    assert np.isfinite(jax.device_get(metrics)["loss"]["total"])
    wood, pickaxe = (int(i) for i in np.asarray(plan.skills)[:2])
    for name in ("experts", "actor", "critic"):
        pairs = zip(
            jax.tree.leaves(before["heads"][name]),
            jax.tree.leaves(after["heads"][name]),
            strict=True,
        )
        for a, b in pairs:
            assert np.array_equal(a[wood], b[wood]) and not np.array_equal(a[pickaxe], b[pickaxe])
    backbone = zip(jax.tree.leaves(before["backbone"]), jax.tree.leaves(after["backbone"]))
    assert any(not np.array_equal(a, b) for a, b in backbone)
