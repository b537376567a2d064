"""Curriculum loop: the trajectory-analysis seam restarts a refined skill."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
from scalar_tasks import FRAMES_PER_UPDATE, configs_of_train, place_table_run

from scalar.algos.ppo_trxl import TRXL_SMOKE
from scalar.algos.scalar.curriculum import train_scalar
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.library import load_library
from scalar.algos.scalar.moe import MoEConfig, init_moe, reset_expert
from scalar.algos.scalar.review import AnalysisConfig
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.analysis.revision import Revision
from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPO_SMOKE
from scalar.skills.expressions import CountExpr
from scalar.skills.schema import SURVIVAL_SHAPING, reward_of

TRUE_KB = str(Path(__file__).parents[2] / "data" / "kb" / "classic_true_recipes.json")


def test_reset_expert_replaces_only_that_expert():
    cfg = MoEConfig(
        obs_dim=3,
        num_actions=2,
        max_skills=4,
        hidden=4,
        depth=4,
        shared_layers=1,
        tile=128,
        max_active=4,
    )
    a, b = init_moe(jax.random.PRNGKey(0), cfg), init_moe(jax.random.PRNGKey(1), cfg)
    out = reset_expert(a, b, 2)
    for name in ("experts", "actor", "critic"):
        for o, x, y in zip(
            jax.tree.leaves(out[name]), jax.tree.leaves(a[name]), jax.tree.leaves(b[name])
        ):
            assert jnp.array_equal(o[2], y[2]) and jnp.array_equal(o[:2], x[:2])
    assert jnp.array_equal(out["shared"][0]["w"], a["shared"][0]["w"])


class RefineOnce:
    """Scripted analyst: the first review of each skill edits its description."""

    name = "scripted"

    def __init__(self):
        self.reviews = []

    def review(self, spec, kb, evidence):
        first = spec.skill_name not in {name for name, _ in self.reviews}
        self.reviews.append((spec.skill_name, evidence.kind))
        if first:
            new = spec.model_copy(update={"description": spec.description + " (refined)"})
            return Revision(new, self.name, ("scripted",))
        return None


NETWORKS = {  # what ``scalar train --preset smoke [--backbone trxl]`` runs
    "fc": (PPO_SMOKE, {}),
    "trxl": (TRXL_SMOKE, {"depth": 2, "shared_layers": 0, "backbone": "trxl"}),
}


@pytest.mark.parametrize("network", ["fc", "trxl"])
def test_refined_skill_restarts_and_its_versions_are_kept(tmp_path, network):
    ppo, scalar = NETWORKS[network]
    # never graduates and always gets failure analysis: a review per skill, whatever happens
    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    cfg = TrainRunConfig(
        EnvConfig("classic"),
        ppo,
        ScalarConfig(**scalar),
        goal="place_table",
        kb_path=TRUE_KB,
        frames_per_skill=8 * 16 * 3,
        graduate_at=1.0,
        analysis=analysis,
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = RefineOnce()
    library = train_scalar(cfg, run, analyst=analyst)
    # reviewed at first success, or at the end of a budget below 2% success
    names = [name for name, _ in analyst.reviews]
    assert names[:2] == ["Collect Wood", "Collect Wood"] and names.count("Place Table") >= 2
    # Place Table restarts after Collect Wood is trained: the library is saved with params
    assert [(r.skill, r.restarts) for r in library.records] == [
        ("Collect Wood", 1),
        ("Place Table", 1),
    ]
    version = json.loads((run.path / "specs" / "collect_wood.v1.json").read_text())
    assert version["after"]["description"].endswith("(refined)")
    assert version["evidence"]["kind"] == analyst.reviews[0][1]
    assert version["analyst"] == "scripted" and "evidence_text" in version
    saved = json.loads((run.path / "library" / "meta.json").read_text())
    # restarts are saved with the library, so the bound holds across a resume
    assert saved["restarts"] == {"Collect Wood": 1, "Place Table": 1}
    assert load_library(run.path / "library").restarts == saved["restarts"]
    wood = next(s for s in saved["kb"]["skills"] if s["skill_name"] == "Collect Wood")
    assert wood["description"].endswith("(refined)")
    assert run.status["state"] == "finished" and run.status["compilations"] == 1
    if network == "trxl":  # the library rebuilds SCALAR-TRXL, and resumes as one
        reloaded = load_library(run.path / "library")
        assert reloaded.backbone.kind == "trxl" and set(reloaded.params) == {"backbone", "heads"}
        assert TrainRunConfig.from_dict(run.config).ppo == ppo


class GrowPlan:
    """Scripted analyst: Place Table suddenly needs a sapling (one more plan step)."""

    name = "scripted"

    def review(self, spec, kb, evidence):
        if spec.skill_name != "Place Table" or "sapling" in spec.requirements:
            return None
        requirements = {**spec.requirements, "sapling": CountExpr(0, 1)}
        new = spec.model_copy(update={"requirements": requirements})
        return Revision(new, self.name, ("needs a sapling",))


def test_a_revision_past_the_compiled_shapes_is_refused_and_the_run_goes_on(tmp_path):
    """A plan that would outgrow max_plan (or the routing bound) cannot be trained by the
    compiled program: the revision is logged as refused, never a crash mid-run."""
    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    cfg = place_table_run(2, max_plan=2, graduate_at=1.0, analysis=analysis)
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    library = train_scalar(cfg, run, analyst=GrowPlan())
    assert [r.skill for r in library.records] == ["Collect Wood", "Place Table"]
    lines = [json.loads(x) for x in (run.path / "analysis.jsonl").read_text().splitlines()]
    refused = [x for x in lines if x.get("refused")]
    assert refused and "more than max_plan 2" in refused[0]["refused"]
    # what was found and proposed stays in the log, though the spec is kept
    assert refused[0]["reasons"] == ["needs a sapling"]
    assert refused[0]["proposed"] == {"requirements": {"sapling": [None, "lambda n: 1"]}}
    assert not (run.path / "specs" / "place_table.v1.json").exists()
    assert run.status["state"] == "finished"


class KeepAll:
    """Scripted analyst that never revises (and counts its reviews)."""

    name = "scripted"

    def __init__(self):
        self.kinds = []

    def review(self, spec, kb, evidence):
        self.kinds.append((spec.skill_name, evidence.kind))


@pytest.mark.parametrize("failure_below", [0.0, 1.01], ids=["band", "failing"])
def test_a_prerequisite_below_graduation_is_analysed_then_retrained_once(tmp_path, failure_below):
    """Algorithm 1: a prerequisite that spends its budget below graduation gets analysis
    (success and failure analysis between the failure threshold and graduation; failure
    analysis below it), then, its spec standing (a survival need, say), one more budget;
    after that the curriculum builds on it, and evaluation says the plan rests on it."""
    from scalar.algos.scalar.evaluate import evaluate_scalar

    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=failure_below)
    cfg = place_table_run(2, graduate_at=1.0, analysis=analysis)
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = KeepAll()
    library = train_scalar(cfg, run, analyst=analyst)
    wood, table = library.records
    assert (wood.skill, wood.retrains, wood.graduated) == ("Collect Wood", 1, False)
    assert table.retrains == 0  # the goal is not retrained: it takes its budget
    kinds = [k for name, k in analyst.kinds if name == "Collect Wood"]
    assert kinds.count("failure") >= 1  # reviewed at the end of its first budget
    assert run.status["frames"] == 3 * 2 * 8 * 16  # two budgets of wood, one of the goal
    result = evaluate_scalar(library, cfg.env, cfg.goal, cfg.scalar.max_plan, episodes=4)
    assert set(result["ungraduated"]) == {"Collect Wood", "Place Table"}
    assert sum(result["ends"].values()) == 4  # each episode ends once
    assert result["ends"].get("success", 0) == round(4 * result["goal_success"]["rate"])
    assert result["ends"].get("running", 0) == result["truncated"]
    if failure_below == 0.0:  # a step cap holds exactly, whatever the host's chunk
        capped = [
            evaluate_scalar(library, cfg.env, cfg.goal, 16, episodes=4, max_steps=37, chunk=c)
            for c in (200, 10)
        ]
        assert capped[0] == capped[1] and capped[0]["length_mean"] <= 37
        assert capped[0]["ends"].get("running", 0) == capped[0]["truncated"]


class ShapeGoalOnce:
    """Scripted analyst: the goal's first failure review turns survival shaping on."""

    name = "scripted"

    def __init__(self, goal: str):
        self.goal, self.reviews = goal, []

    def review(self, spec, kb, evidence):
        self.reviews.append((spec.skill_name, evidence.kind, evidence.frames))
        if spec.skill_name != self.goal or evidence.kind != "failure":
            return None
        if reward_of(spec).survival > 0:
            return None
        shaped = reward_of(spec).model_copy(update={"survival": SURVIVAL_SHAPING})
        return Revision(spec.model_copy(update={"reward": shaped}), self.name, ("scripted",))


def test_a_goal_whose_rate_reached_the_threshold_is_not_failing_at_a_dip():
    """The goal's mid-budget review reads the best windowed rate of the segment: a diamond
    run's goal rose to 4.5% and was restarted at a 0.5% window (the threshold is 2%)."""
    from scalar.algos.scalar.curriculum import SkillProgress

    tracker = SkillProgress(window=2, min_attempts=100)
    for successes, attempts in ((9, 90), (0, 90), (0, 100), (0, 100)):
        tracker.add(
            {"target_successes": successes, "target_attempts": attempts, "frames": 1, "episodes": 1}
        )
    assert tracker.rate == 0.0 and tracker.peak == 9 / 180  # 9 of 90 alone: too few attempts
    tracker.new_segment()
    assert tracker.peak == 0.0
    tracker.add({"target_successes": 2, "target_attempts": 100, "frames": 1, "episodes": 1})
    assert tracker.peak == 0.01


def test_a_goal_whose_rate_rises_below_the_threshold_is_learning():
    """A segment whose success rate is above the segment's before is rising, however far
    below the failure threshold: an attempt's first segment with any success, a later one
    that beats it. Flat or falling is not; the peak's window plays no part."""
    from scalar.algos.scalar.curriculum import SkillProgress

    def segment(tracker, successes, attempts):
        tracker.add(
            {"target_successes": successes, "target_attempts": attempts, "frames": 1, "episodes": 1}
        )

    tracker = SkillProgress(window=2, min_attempts=100)
    segment(tracker, 0, 500)
    assert not tracker.rising  # no success yet: stuck
    tracker.new_segment()
    segment(tracker, 1, 400)
    segment(tracker, 3, 600)
    assert tracker.segment_rate == 4 / 1000 and tracker.rising  # 0 -> 0.4%
    tracker.new_segment()
    assert tracker.previous_rate == 4 / 1000 and not tracker.rising  # nothing yet
    segment(tracker, 4, 1000)
    assert not tracker.rising  # 0.4% again: flat
    segment(tracker, 2, 200)
    assert tracker.rising  # 6 of 1,200
    tracker.new_segment()
    segment(tracker, 1, 1000)
    assert not tracker.rising  # falling
    resumed = SkillProgress(**{k: v for k, v in vars(tracker).items() if "segment" not in k})
    assert resumed.previous_rate == tracker.previous_rate  # a checkpoint's tracker


def test_a_rising_goal_gets_no_mid_budget_failure_review(tmp_path, monkeypatch):
    """The goal's mid-budget failure reviews are for a goal that is not learning: while
    its segments' success rates rise, only the review at the end of its budget runs."""
    from scalar.algos.scalar.curriculum import SkillProgress

    monkeypatch.setattr(SkillProgress, "rising", property(lambda self: True))
    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    total = FRAMES_PER_UPDATE * (2 + 6)
    cfg = place_table_run(
        2, total_frames=total, goal_success=1.01, max_retrains=0, analysis=analysis
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = ShapeGoalOnce("Place Table")
    train_scalar(cfg, run, analyst=analyst)
    goal = [
        frames
        for name, kind, frames in analyst.reviews
        if (name, kind) == ("Place Table", "failure")
    ]
    assert goal == [6 * FRAMES_PER_UPDATE]  # at the end of its budget alone
    assert run.status["frames"] == total and run.status["state"] == "finished"


def test_a_failing_goal_is_reviewed_after_each_frames_per_skill_and_restarts(tmp_path, resets):
    """The goal takes what remains of --total-frames; failure analysis does not wait for
    all of it to be spent: after each frames_per_skill of it below the failure threshold
    the goal is reviewed, and a revision starts its budget again with what then remains.
    A revision of its reward alone (survival shaping) is counted as a reshape, not a
    restart, and by default trains a fresh expert, as a restart does."""
    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    total = FRAMES_PER_UPDATE * (2 + 6)  # Collect Wood's 2 updates, 6 left for the goal
    cfg = place_table_run(
        2, total_frames=total, goal_success=1.01, max_retrains=0, analysis=analysis
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = ShapeGoalOnce("Place Table")
    library = train_scalar(cfg, run, analyst=analyst)
    goal = [(kind, frames) for name, kind, frames in analyst.reviews if name == "Place Table"]
    failures = [frames for kind, frames in goal if kind == "failure"]
    # after 2 updates (revised: restart), after 2 more of the restart, at its end (4)
    assert failures == [2 * FRAMES_PER_UPDATE, 2 * FRAMES_PER_UPDATE, 4 * FRAMES_PER_UPDATE]
    wood, table = library.records
    assert (table.skill, table.frames) == ("Place Table", 4 * FRAMES_PER_UPDATE)
    assert (table.restarts, table.reshapes) == (0, 1)
    assert resets == [table.skill_id]  # reshape_keeps_expert is off by default
    saved = json.loads((run.path / "library" / "meta.json").read_text())
    assert saved["reshapes"] == {"Place Table": 1} and saved["restarts"] == {}
    assert load_library(run.path / "library").reshapes == saved["reshapes"]
    spec = next(s for s in saved["kb"]["skills"] if s["skill_name"] == "Place Table")
    assert spec["reward"]["survival"] == SURVIVAL_SHAPING
    assert run.status["frames"] == total and run.status["state"] == "finished"


class ShapeThenRefine:
    """Scripted analyst: each failure review of the goal revises it: its reward pays for
    food, then drink, then its operator text changes, then its reward adds energy."""

    name = "scripted"

    def __init__(self, goal: str):
        self.goal, self.reviews = goal, []

    def review(self, spec, kb, evidence):
        from scalar.skills.schema import shaped_for_survival

        if spec.skill_name != self.goal or evidence.kind != "failure":
            return None
        self.reviews.append(evidence.frames)
        reward = reward_of(spec)
        paid = reward.weighed_needs() if reward.survival else ()
        for need in ("food", "drink"):
            if need not in paid:
                return Revision(shaped_for_survival(spec, need), self.name, (need,))
        if not spec.description.endswith(" +"):
            new = spec.model_copy(update={"description": spec.description + " +"})
            return Revision(new, self.name, ("refined",))
        return Revision(shaped_for_survival(spec, "energy"), self.name, ("energy",))


def test_reward_revisions_have_their_own_bound_and_can_keep_the_expert(tmp_path, resets):
    """Survival shaping does not spend the goal's restarts: the goal is shaped for two
    needs (max_reshapes 2) on the same expert (``reshape_keeps_expert``), then restarted
    with a fresh expert for a
    change of its operator text; a third need is refused by max_reshapes at each later
    review, logged, and the goal trains on to the end of its budget (a refused revision
    never ends a skill's training)."""
    from scalar.skills import parse_kb

    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    total = FRAMES_PER_UPDATE * (2 + 14)  # Collect Wood's 2 updates, 14 for the goal
    cfg = place_table_run(
        2,
        total_frames=total,
        goal_success=1.01,
        max_retrains=0,
        max_restarts=2,
        max_reshapes=2,
        reshape_keeps_expert=True,
        analysis=analysis,
    )
    run = RunDir.create(tmp_path / "run", cfg.to_dict())
    analyst = ShapeThenRefine("Place Table")
    library = train_scalar(cfg, run, analyst=analyst)
    wood, table = library.records
    assert (table.restarts, table.reshapes) == (1, 2)
    assert resets == [table.skill_id]  # the one restart alone replaced the expert
    spec = parse_kb(library.kb).skill("Place Table")
    assert reward_of(spec).weighed_needs() == ("food", "drink")
    assert spec.description.endswith(" +")
    # revised after 2 updates three times (8 updates then left), then energy is refused
    # after 2, 4 and 6 of them and at the end of the budget (8)
    step = FRAMES_PER_UPDATE
    assert analyst.reviews == [2 * step] * 4 + [4 * step, 6 * step, 8 * step]
    assert table.frames == 8 * step and run.status["frames"] == total
    lines = [json.loads(x) for x in (run.path / "analysis.jsonl").read_text().splitlines()]
    refused = [x for x in lines if x.get("refused")]
    assert [x["refused"] for x in refused] == ["its reward was revised 2 times (max_reshapes)"] * 4
    assert refused[0]["reasons"] == ["energy"]
    # food+drink -> every need (written as the bare weight)
    assert refused[0]["proposed"] == {"reward": {"survival": ["0.1 food+drink", "0.1"]}}
    assert run.status["state"] == "finished"


def test_reshape_keeps_expert_is_recorded_and_older_configs_keep_their_meaning(tmp_path):
    """Off by default and on the CLI; a config written with max_reshapes but before the
    switch kept the expert on a reshape (cdb647a), one from before either restarted."""
    from scalar.algos.scalar.run_config import TrainRunConfig

    cfg = place_table_run(1).to_dict()
    assert cfg["reshape_keeps_expert"] is False
    assert TrainRunConfig.from_dict(cfg | {"reshape_keeps_expert": True}).reshape_keeps_expert
    with pytest.raises(ValueError, match="reshape_keeps_expert must be true or false"):
        TrainRunConfig.from_dict(cfg | {"reshape_keeps_expert": 1})
    del cfg["reshape_keeps_expert"]
    assert TrainRunConfig.from_dict(cfg).reshape_keeps_expert is True
    del cfg["max_reshapes"]
    assert TrainRunConfig.from_dict(cfg).reshape_keeps_expert is False
    made = configs_of_train(tmp_path, [], ["--reshape-keeps-expert"])
    assert [c.reshape_keeps_expert for _, c in made] == [False, True]
    assert [saved["reshape_keeps_expert"] for saved, _ in made] == [False, True]


def test_survival_review_is_recorded_and_reaches_the_analyst(tmp_path):
    """``--survival-review`` is stored in config.json (older configs read ``first``), a
    bad stored value is a ValueError naming the field, and the run's analyst is built
    with it."""
    from scalar.algos.scalar.run_analyst import build_analyst
    from scalar.analysis.symbolic_analyst import SymbolicAnalyst
    from scalar.symbolic.registry import get_registry

    made = configs_of_train(tmp_path, [], ["--survival-review", "exhausted"])
    assert [saved["analysis"]["survival_needs"] for saved, _ in made] == ["first", "exhausted"]
    assert [c.analysis.survival_needs for _, c in made] == ["first", "exhausted"]
    cfg = made[1][0]
    old = cfg | {"analysis": {k: v for k, v in cfg["analysis"].items() if k != "survival_needs"}}
    assert TrainRunConfig.from_dict(old).analysis.survival_needs == "first"
    bad = cfg | {"analysis": cfg["analysis"] | {"survival_needs": "every"}}
    with pytest.raises(ValueError, match="analysis.survival_needs must be one of"):
        TrainRunConfig.from_dict(bad)
    parsed = made[1][1]
    analyst = build_analyst(
        parsed.llm, True, get_registry("classic"), tmp_path, parsed.analysis.survival_needs
    )
    assert isinstance(analyst, SymbolicAnalyst) and analyst.survival_needs == "exhausted"
