"""Trajectory analysis after training (§4.5, online adaptation): ``scalar analyze RUN_DIR``.

The trained library runs its whole goal plan from fresh worlds while every skill's
executions are recorded; each skill with enough successful executions is reviewed
as a trained skill. Revised specs go into the library's KB (so the next plan and
``scalar eval`` use them) and into RUN_DIR/specs with their evidence; no policy is
retrained. ``--recipes`` records in a game whose recipes changed, to adapt the plan.
"""

from __future__ import annotations

from dataclasses import replace

import jax

from scalar.algos.scalar.chain import PlanArrays
from scalar.algos.scalar.curriculum import make_learner
from scalar.algos.scalar.library import load_library, save_library
from scalar.algos.scalar.review import TrajectoryAnalysis, replace_skill
from scalar.algos.scalar.run_analyst import build_analyst
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.analysis.revision import Analyst, Revision
from scalar.envs.craftax import CraftaxEnv
from scalar.experiments.rundir import RunDir
from scalar.planner import plan as make_plan
from scalar.skills import parse_kb
from scalar.skills.compile import compile_skills, skill_index

_AS_TRAINED = object()


def analyze_run(
    run: RunDir,
    analyst: Analyst | None = None,
    rounds: int = 4,
    seed: int = 0,
    recipes=_AS_TRAINED,
) -> list[Revision]:
    """Review every skill of the run's goal plan from fresh executions; the revisions.

    ``recipes`` (a ``Recipes``, or None for the game's) records in a game whose recipes
    differ from the ones the run trained with: the paper's online adaptation."""
    cfg = TrainRunConfig.from_dict(run.config)
    if recipes is not _AS_TRAINED:
        cfg = replace(cfg, env=replace(cfg.env, recipes=recipes))
    lib_path = run.path / "library"
    library = load_library(lib_path)
    if library.params is None:
        raise ValueError(f"{run.path}: no trained skill to analyse yet")
    kb = parse_kb(library.kb)
    env = CraftaxEnv(cfg.env)
    analyst = analyst or build_analyst(
        cfg.llm, True, env.registry, run.path, cfg.analysis.survival_needs
    )
    scalar = replace(cfg.scalar, max_active=library.moe.max_active)  # routing as trained
    learner = make_learner(env, cfg.ppo, scalar, cfg.frames_per_skill, reset_prob=0.0)
    steps = []
    merge = cfg.ephemeral_substitution
    for step in make_plan(
        kb, cfg.goal, merge_ephemeral=merge
    ).steps:  # the trained prefix of the goal plan
        if step.skill not in library.trained:
            break
        steps.append(step)
    if not steps:
        raise ValueError(f"{run.path}: no trained skill in the goal plan")
    ids = skill_index(kb.skills)
    table = compile_skills(
        kb.skills, env.registry, max_skills=cfg.scalar.max_skills, health_regain=cfg.health_regain
    )
    plan = PlanArrays.build([(ids[s.skill], s.n) for s in steps], cfg.scalar.max_plan)
    state = learner.init(jax.random.PRNGKey(seed), table, plan, reset_prob=0.0)
    state = state.replace(params=library.params)
    settings = replace(cfg.analysis, max_rounds=rounds)
    analysis = TrajectoryAnalysis(
        learner, analyst, env.registry, settings, run, cfg.goal, merge_ephemeral=merge
    )
    revisions = analysis.review_trained(state, kb, steps)
    for revision in revisions:
        kb = replace_skill(kb, revision.spec)
    if revisions:
        library.kb = kb.model_dump(mode="json")
        save_library(lib_path, library)
    return revisions
