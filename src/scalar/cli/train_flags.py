"""``scalar train``'s flags, checked and resolved into a run's configuration before
anything is created: the SCALAR config (``TrainRunConfig``) and the LLM settings."""

from __future__ import annotations

from scalar.cli.common import check_env, check_reset_reserve, fail, parse_recipes


def scalar_config(
    env,
    goal,
    kb,
    preset,
    frames_per_skill,
    reset_prob,
    graduate_at,
    shared_layers,
    num_envs,
    hidden,
    seed,
    analysis,
    llm,
    backbone="fc",
    settings=(),
    memory_restores=True,
    recipes=None,
    eval_every=None,
    eval_episodes=256,
    max_skills=32,
    total_frames=None,
    ephemeral_substitution=True,
    reset_reserve=4,
    max_active=None,
    checkpoint_every=None,
    health_regain=True,
    reshape_keeps_expert=False,
    train_experts="plan",
):
    """Check ``scalar train``'s flags and resolve them into a TrainRunConfig; every bad
    value stops with one line (``fail``) before anything is created."""
    from scalar.algos import get_algorithm
    from scalar.algos.scalar.learner import TRAIN_EXPERTS, ScalarConfig
    from scalar.algos.scalar.run_config import TrainRunConfig, load_run_kb
    from scalar.envs.craftax import EnvConfig
    from scalar.planner import PlanningError, parse_goal
    from scalar.rl.config import derive
    from scalar.skills import KBError

    check_env(env)
    if frames_per_skill <= 0:
        fail(f"--frames-per-skill must be > 0, got {frames_per_skill}")
    if not 0.0 <= reset_prob <= 1.0:
        fail(f"--reset-prob must be in [0, 1], got {reset_prob}")
    if not 0.0 < graduate_at <= 1.0:
        fail(f"--graduate-at must be in (0, 1], got {graduate_at}")
    if backbone not in ("fc", "trxl"):
        fail(f"--backbone must be fc or trxl, got {backbone!r}")
    if shared_layers is None:
        shared_layers = 1 if backbone == "fc" else 0
    if backbone == "fc" and not memory_restores:
        fail("--no-memory-restores applies to SCALAR-TRXL (--backbone trxl) only")
    if backbone == "trxl" and shared_layers != 0:
        fail("--shared-layers: SCALAR-TRXL shares the whole transformer (only 0 applies)")
    if not 0 <= shared_layers <= 3:
        fail(f"--shared-layers must be in 0..3, got {shared_layers}")
    if kb is not None and not kb.is_file():
        fail(f"--kb {kb}: no such file")
    if eval_every is not None and eval_every < 0:
        fail(f"--eval-every must be >= 0 (0: no curves), got {eval_every}")
    if max_skills < 1:
        fail(f"--max-skills must be >= 1, got {max_skills}")
    if max_active is not None and not 1 <= max_active <= max_skills:
        fail(f"--max-active must be in 1..--max-skills ({max_skills}), got {max_active}")
    if train_experts not in TRAIN_EXPERTS:
        fail(f"--train-experts must be one of {', '.join(TRAIN_EXPERTS)}, got {train_experts!r}")
    if total_frames is not None and total_frames <= 0:
        fail(f"--total-frames must be > 0, got {total_frames}")
    if eval_episodes < 1:
        fail(f"--eval-episodes must be >= 1, got {eval_episodes}")
    if checkpoint_every is not None and checkpoint_every < 0:
        fail(
            f"--checkpoint-every must be >= 0 (0: at skill boundaries only), got {checkpoint_every}"
        )
    try:
        from scalar.rl.algorithm import parse_setting

        # SCALAR-TRXL: PPO-TRXL's values and transformer, experts of two layers
        algorithm = get_algorithm("ppo-trxl" if backbone == "trxl" else "scalar")
        overrides = dict(parse_setting(algorithm.config_type, s) for s in settings)
        ppo = algorithm.preset(preset, num_envs=num_envs, hidden=hidden, **overrides)
        if backbone == "trxl":
            from scalar.algos.ppo_trxl import check_trxl

            check_trxl(ppo)
            scalar = ScalarConfig(
                max_skills=max_skills,
                shared_layers=0,
                depth=2,
                backbone="trxl",
                memory_restores=memory_restores,
                max_active=max_active,
                train_experts=train_experts,
            )
        else:
            scalar = ScalarConfig(
                max_skills=max_skills,
                shared_layers=shared_layers,
                max_active=max_active,
                train_experts=train_experts,
            )
        per_update = derive(ppo, frames_per_skill).frames_per_update
        if checkpoint_every is None:
            from scalar.cli.runs_cli import CHECKPOINT_FRAMES

            checkpoint_every = max(1, round(CHECKPOINT_FRAMES / per_update))
        cfg = TrainRunConfig(
            EnvConfig(
                name=env,
                recipes=parse_recipes(recipes, env),
                reset_reserve=check_reset_reserve(reset_reserve),
            ),
            ppo,
            scalar,
            goal,
            str(kb.absolute()) if kb else None,
            frames_per_skill,
            total_frames,
            reset_prob,
            graduate_at,
            seed=seed,
            analysis=analysis,
            llm=llm,
            eval_every=max(1, frames_per_skill // 8) if eval_every is None else eval_every,
            eval_episodes=eval_episodes,
            ephemeral_substitution=ephemeral_substitution,
            checkpoint_every=checkpoint_every,
            health_regain=health_regain,
            reshape_keeps_expert=reshape_keeps_expert,
        )
        knowledge = load_run_kb(cfg)
        if knowledge.env != env:
            fail(f"--kb {kb} is a {knowledge.env!r} knowledge base, not {env!r}")
        if len(knowledge.skills) > max_skills:
            fail(
                f"the KB has {len(knowledge.skills)} skills, more than --max-skills {max_skills} "
                "(K_max, the experts a run allocates)"
            )
        from scalar.planner import plan as make_plan
        from scalar.symbolic.registry import get_registry

        parse_goal(goal, knowledge, get_registry(env))
        steps = make_plan(knowledge, goal, merge_ephemeral=ephemeral_substitution).steps
        distinct = len({s.skill for s in steps})
        if max_active is not None and distinct > max_active:
            fail(
                f"--max-active {max_active}: the goal plan already routes {distinct} distinct "
                "skills"
            )
    except KBError as err:
        fail(f"--kb {kb}: {str(err).splitlines()[0]}")
    except (ValueError, PlanningError) as err:
        fail(str(err).splitlines()[0])
    return cfg


def llm_settings(spec, base_url, offline, budget_usd, cache, price_in=None, price_out=None):
    """Check the --llm flags (and that a key exists) before anything is created."""
    from scalar.algos.scalar.run_analyst import LLMSettings
    from scalar.llm import default_llm_spec, missing_key, parse_llm_spec

    spec = spec or default_llm_spec()
    try:
        provider, _ = parse_llm_spec(spec)
    except ValueError as err:
        fail(str(err))
    if budget_usd is not None and budget_usd < 0:
        fail(f"--llm-budget-usd must be >= 0, got {budget_usd}")
    for flag, value in (("--llm-price-in", price_in), ("--llm-price-out", price_out)):
        if value is not None and value < 0:
            fail(f"{flag} must be >= 0, got {value}")
    if provider != "none" and not offline:
        problem = missing_key(provider, base_url)
        if problem:
            fail(f"--llm {spec}: {problem}")
    return LLMSettings(
        spec,
        base_url,
        offline,
        budget_usd,
        str(cache.absolute()) if cache else None,
        price_in,
        price_out,
    )
