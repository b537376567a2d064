"""SCALAR learner on real Craftax: one compilation while plans and tables change."""

from pathlib import Path

import jax
import numpy as np

from scalar.algos.scalar.chain import PlanArrays
from scalar.algos.scalar.learner import ScalarConfig, ScalarLearner
from scalar.rl.config import PPOConfig
from scalar.skills import load_bundled_kb, load_kb
from scalar.skills.compile import compile_skills, skill_index

TRUE_KB = Path(__file__).parents[2] / "data" / "kb" / "classic_true_recipes.json"


def test_update_compiles_once_across_plans_and_tables(classic_env):
    cfg = PPOConfig(num_envs=8, num_steps=8, num_minibatches=2, hidden=32, update_epochs=1)
    learner = ScalarLearner(
        classic_env,
        cfg,
        ScalarConfig(max_skills=24, max_plan=6, tile=8),
        frames_per_skill=8 * 8 * 10,
    )
    true_kb, hand_kb = load_kb(TRUE_KB), load_bundled_kb("classic")
    reg = classic_env.registry
    tables = [compile_skills(kb.skills, reg, max_skills=24) for kb in (true_kb, hand_kb)]
    ids = skill_index(true_kb.skills)
    plans = [
        PlanArrays.build([(ids["Collect Wood"], 1)], 6),
        PlanArrays.build(
            [(ids["Collect Wood"], 3), (ids["Place Table"], 1), (ids["Make Wood Pickaxe"], 1)], 6
        ),
    ]
    state = learner.init(jax.random.PRNGKey(0), tables[0], plans[0], 0.9)
    for i in range(4):
        state, metrics = learner.update(state)
        state = learner.set_task(state, tables[i % 2], plans[(i + 1) % 2])
    assert learner.trace_count == 1
    m = jax.device_get(metrics)
    assert m["frames"] == 64 and 0 <= m["target_frames"] <= 64
    assert np.isfinite(m["loss"]["total"])


def test_plans_beyond_the_routing_bound_are_refused(classic_env):
    import pytest

    cfg = PPOConfig(num_envs=8, num_steps=8, num_minibatches=2, hidden=16)
    learner = ScalarLearner(
        classic_env, cfg, ScalarConfig(max_skills=8, max_plan=4, max_active=2), frames_per_skill=640
    )
    with pytest.raises(ValueError, match="3 distinct skills"):
        learner.check_plan(PlanArrays.build([(0, 1), (1, 1), (2, 1)], 4))
    learner.check_plan(PlanArrays.build([(0, 1), (1, 1), (0, 2)], 4))  # repeats are fine


def test_update_trains_the_plans_experts_and_leaves_the_rest_untouched(classic_env):
    """The PPO step runs on a compact copy of the plan's experts; others stay bit-equal,
    their Adam moments too (no drift of trained skills outside the plan)."""
    import jax.numpy as jnp

    from scalar.algos.scalar.moe import active_experts, put_experts, take_experts

    cfg = PPOConfig(num_envs=8, num_steps=8, num_minibatches=2, hidden=16, update_epochs=1)
    learner = ScalarLearner(
        classic_env,
        cfg,
        ScalarConfig(max_skills=24, max_plan=4, max_active=3),
        frames_per_skill=8 * 8 * 10,
    )
    kb = load_kb(TRUE_KB)
    table = compile_skills(kb.skills, classic_env.registry, max_skills=24)
    ids = skill_index(kb.skills)
    plan = PlanArrays.build([(ids["Collect Wood"], 2), (ids["Place Table"], 1)], 4)
    active = active_experts(plan, learner.network_config)
    assert active.tolist() == sorted([ids["Collect Wood"], ids["Place Table"]]) + [24]
    state = learner.init(jax.random.PRNGKey(0), table, plan, 0.9)
    # give every expert a non-zero Adam moment, as after earlier training
    clip, adam = state.opt_state
    bump = lambda tree: jax.tree.map(lambda x: x + 0.5, tree)  # noqa: E731
    state = state.replace(opt_state=(clip, adam._replace(mu=bump(adam.mu), nu=bump(adam.nu))))
    before = jax.device_get((state.params, state.opt_state))
    state, _ = learner.update(state)
    after = jax.device_get((state.params, state.opt_state))
    rows = set(active.tolist()) - {24}
    w0, w1 = before[0]["experts"][0]["w"], after[0]["experts"][0]["w"]
    for e in range(24):
        same = np.array_equal(w0[e], w1[e])
        assert same == (e not in rows), e
    mu0 = before[1][1].mu["actor"]["w"]
    mu1 = after[1][1].mu["actor"]["w"]
    assert all(np.array_equal(mu0[e], mu1[e]) for e in range(24) if e not in rows)
    assert not np.array_equal(before[0]["shared"][0]["w"], after[0]["shared"][0]["w"])
    # take/put round-trip is the identity
    params = state.params
    back = put_experts(params, take_experts(params, active), active)
    assert all(
        jnp.array_equal(a, b) for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(params))
    )


def test_advantages_discount_each_step_by_the_skill_that_acted(classic_env):
    """A skill with reward.discount (what failure analysis gives a skill whose agents die
    of a need) discounts its own steps by it; the others keep the run's gamma, and GAE
    still runs across the boundary between them."""
    import jax.numpy as jnp

    from scalar.rl.ppo import compute_gae
    from scalar.rl.skeleton import Rollout
    from scalar.skills.schema import reward_of

    cfg = PPOConfig(num_envs=8, num_steps=8, num_minibatches=2, hidden=16, gamma=0.99)
    learner = ScalarLearner(
        classic_env, cfg, ScalarConfig(max_skills=24, max_plan=4), frames_per_skill=640
    )
    kb = load_kb(TRUE_KB)
    ids = skill_index(kb.skills)
    reward = reward_of(kb.skill("Place Table")).model_copy(update={"discount": 0.997})
    specs = [
        s.model_copy(update={"reward": reward}) if s.skill_name == "Place Table" else s
        for s in kb.skills
    ]
    table = compile_skills(specs, classic_env.registry, max_skills=24)
    plan = PlanArrays.build([(ids["Collect Wood"], 2), (ids["Place Table"], 1)], 4)
    state = learner.init(jax.random.PRNGKey(0), table, plan, 0.9)
    rng = np.random.default_rng(0)
    t, n = 8, 8
    acted = np.where(np.arange(t)[:, None] < 4, ids["Collect Wood"], ids["Place Table"])
    acted = np.broadcast_to(acted, (t, n)).astype(np.int32)
    rollout = Rollout(
        obs=jnp.zeros((t, n, 1)),
        actions=jnp.zeros((t, n), jnp.int32),
        log_probs=jnp.zeros((t, n)),
        values=jnp.asarray(rng.normal(size=(t, n)), jnp.float32),
        rewards=jnp.asarray(rng.normal(size=(t, n)), jnp.float32),
        dones=jnp.asarray(rng.random((t, n)) < 0.1),
        extras=jnp.asarray(acted),
    )
    last = jnp.asarray(rng.normal(size=n), jnp.float32)
    _, _, adv, targets = learner.advantages(state, rollout, last)
    gamma = jnp.where(jnp.asarray(acted) == ids["Place Table"], 0.997, 0.99)
    want, want_targets = compute_gae(
        rollout.rewards, rollout.values, rollout.dones, last, gamma, 0.8
    )
    np.testing.assert_allclose(adv, want, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(targets, want_targets, rtol=1e-6, atol=1e-6)
    run_gamma, _ = compute_gae(rollout.rewards, rollout.values, rollout.dones, last, 0.99, 0.8)
    assert not np.allclose(adv, run_gamma, atol=1e-4)
    # the KB's own table (no discounts) gives the run's gamma everywhere
    plain = learner.set_task(
        state, compile_skills(kb.skills, classic_env.registry, max_skills=24), plan
    )
    np.testing.assert_allclose(learner.advantages(plain, rollout, last)[2], run_gamma, rtol=1e-6)


def test_training_the_target_alone_fixes_the_prerequisites_experts(classic_env):
    """``train_experts="target"`` (Appendix D): an update changes the target's expert and
    the shared layer, and leaves the prerequisite's expert and its Adam moments bit-equal
    although its samples are in the batch; on one minibatch, the gradient of the shared
    layer and of the target's expert is the joint update's."""
    import jax.numpy as jnp
    import pytest

    from scalar.algos.scalar.moe import active_experts, take_experts

    cfg = PPOConfig(num_envs=8, num_steps=16, num_minibatches=1, hidden=16, update_epochs=1)
    kb = load_kb(TRUE_KB)
    table = compile_skills(kb.skills, classic_env.registry, max_skills=24)
    ids = skill_index(kb.skills)
    wood, place = ids["Collect Wood"], ids["Place Table"]
    plan = PlanArrays.build([(wood, 1), (place, 1)], 4)
    learners = {
        rule: ScalarLearner(
            classic_env,
            cfg,
            ScalarConfig(max_skills=24, max_plan=4, max_active=3, train_experts=rule),
            frames_per_skill=8 * 16 * 10,
        )
        for rule in ("plan", "target")
    }
    target = learners["target"]
    state = target.init(jax.random.PRNGKey(3), table, plan, 0.0)
    half = jnp.arange(cfg.num_envs, dtype=jnp.int32) % 2  # half the envs on each step
    state = state.replace(chain=state.chain.replace(pointer=half))
    # the same rollout, advantages and minibatch for both rules
    _, rollout, _ = target.collect(state, jax.random.PRNGKey(4))
    acted = np.asarray(rollout.extras)
    assert (acted == wood).any() and (acted == place).any()  # both skills in the batch
    last = jnp.zeros(cfg.num_envs)
    grads = {}
    for rule, learner in learners.items():
        _, ro, adv, targets = learner.advantages(state, rollout, last)
        batch = learner.batch(state, ro, adv, targets)
        params = learner.trainable(state)[0]
        grads[rule] = jax.grad(lambda p, lr=learner, b=batch: lr.loss(state, p, b)[0])(params)
    rank = active_experts(plan, learners["plan"].network_config).tolist().index(place)
    want = take_experts(grads["plan"], jnp.array([rank]))
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6), grads["target"], want
    )
    # a whole update
    before = jax.device_get((state.params, state.opt_state))
    after_state, _ = target.update(state)
    after = jax.device_get((after_state.params, after_state.opt_state))
    for name in ("experts", "actor", "critic"):
        leaves0 = jax.tree.leaves(before[0][name])
        leaves1 = jax.tree.leaves(after[0][name])
        for a, b in zip(leaves0, leaves1, strict=True):
            assert np.array_equal(a[wood], b[wood]) and not np.array_equal(a[place], b[place])
    adam0, adam1 = before[1][1], after[1][1]
    assert np.array_equal(adam0.mu["actor"]["w"][wood], adam1.mu["actor"]["w"][wood])
    assert not np.array_equal(adam0.mu["actor"]["w"][place], adam1.mu["actor"]["w"][place])
    assert not np.array_equal(before[0]["shared"][0]["w"], after[0]["shared"][0]["w"])
    with pytest.raises(ValueError, match="train_experts must be one of plan, target"):
        ScalarConfig(train_experts="all")
