"""Curriculum loop: the trajectory-analysis seam restarts a refined skill."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp

from scalar.envs.craftax import EnvConfig
from scalar.experiments.curriculum import TrainRunConfig, reset_expert, train_scalar
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPOConfig
from scalar.rl.moe import MoEConfig, init_moe
from scalar.rl.scalar_learner import ScalarConfig

TRUE_KB = str(Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json")


def test_reset_expert_replaces_only_that_expert():
    cfg = MoEConfig(obs_dim=3, num_actions=2, max_skills=4, hidden=4)
    a, b = init_moe(jax.random.PRNGKey(0), cfg), init_moe(jax.random.PRNGKey(1), cfg)
    out = reset_expert(a, b, 2)
    for name in ("experts", "actor", "critic"):
        for o, x, y in zip(jax.tree.leaves(out[name]), jax.tree.leaves(a[name]),
                           jax.tree.leaves(b[name])):  # fmt: skip
            assert jnp.array_equal(o[2], y[2]) and jnp.array_equal(o[:2], x[:2])
    assert jnp.array_equal(out["shared"][0]["w"], a["shared"][0]["w"])


class RefineOnce:
    """Scripted analyst: the first review of Collect Wood raises its count by one."""

    def __init__(self):
        self.reviews = []

    def review(self, spec, evidence):
        self.reviews.append((spec.skill_name, evidence["success_rate"]))
        if spec.skill_name == "Collect Wood" and len(self.reviews) == 1:
            return spec.model_copy(update={"description": spec.description + " (refined)"})
        return None


def test_refined_skill_restarts_and_its_versions_are_kept(tmp_path):
    ppo = PPOConfig(num_envs=8, num_steps=16, num_minibatches=2, hidden=16, update_epochs=1)
    cfg = TrainRunConfig(EnvConfig("classic"), ppo, ScalarConfig(max_skills=24, max_plan=4),
                         goal="place_table", kb_path=TRUE_KB, frames_per_skill=8 * 16 * 3)  # fmt: skip
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = RefineOnce()
    library = train_scalar(cfg, run, analyst=analyst)
    assert [name for name, _ in analyst.reviews] == ["Collect Wood", "Collect Wood", "Place Table"]
    assert [(r.skill, r.restarts) for r in library.records] == [("Collect Wood", 1),
                                                                 ("Place Table", 0)]  # fmt: skip
    version = json.loads((run.path / "specs" / "collect_wood.v1.json").read_text())
    assert version["after"]["description"].endswith("(refined)")
    assert "success_rate" in version["evidence"]
    saved = json.loads((run.path / "library" / "library.json").read_text())
    wood = next(s for s in saved["kb"]["skills"] if s["skill_name"] == "Collect Wood")
    assert wood["description"].endswith("(refined)")
    assert run.status["state"] == "finished" and run.status["compilations"] == 1
