"""SCALAR learner on real Craftax: one compilation while plans and tables change."""

from pathlib import Path

import jax
import numpy as np

from scalar.rl.chain import PlanArrays
from scalar.rl.config import PPOConfig
from scalar.rl.scalar_learner import ScalarConfig, ScalarLearner
from scalar.skills import load_bundled_kb, load_kb
from scalar.skills.compile import compile_skills, skill_index

TRUE_KB = Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json"


def test_update_compiles_once_across_plans_and_tables(classic_env):
    cfg = PPOConfig(num_envs=8, num_steps=8, num_minibatches=2, hidden=32, update_epochs=1)
    learner = ScalarLearner(classic_env, cfg, ScalarConfig(max_skills=24, max_plan=6, tile=8),
                            frames_per_skill=8 * 8 * 10)  # fmt: skip
    true_kb, hand_kb = load_kb(TRUE_KB), load_bundled_kb("classic")
    reg = classic_env.registry
    tables = [compile_skills(kb.skills, reg, max_skills=24) for kb in (true_kb, hand_kb)]
    ids = skill_index(true_kb.skills)
    plans = [
        PlanArrays.build([(ids["Collect Wood"], 1)], 6),
        PlanArrays.build(
            [(ids["Collect Wood"], 3), (ids["Place Table"], 1), (ids["Make Wood Pickaxe"], 1)], 6
        ),  # fmt: skip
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
    learner = ScalarLearner(classic_env, cfg, ScalarConfig(max_skills=8, max_plan=4, max_active=2),
                            frames_per_skill=640)  # fmt: skip
    with pytest.raises(ValueError, match="3 distinct skills"):
        learner.check_plan(PlanArrays.build([(0, 1), (1, 1), (2, 1)], 4))
    learner.check_plan(PlanArrays.build([(0, 1), (1, 1), (0, 2)], 4))  # repeats are fine
