"""The ``scalar`` command: thin typer wrappers over scalar.experiments."""

from __future__ import annotations

from pathlib import Path

import typer

from scalar.cli.common import (
    EVAL_EVERY_HELP,
    RECIPES_HELP,
    RESET_RESERVE_HELP,
    _default_out,
    _sigterm_as_interrupt,
    console,
    fail,
    mark_running,
    progress_of,
)
from scalar.cli.train_flags import llm_settings, scalar_config

app = typer.Typer(
    help="SCALAR: LLM-proposed, RL-trained, composable skills for Craftax.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _run_curriculum(cfg, run) -> None:
    from scalar import jaxcache
    from scalar.algos.scalar.curriculum import train_scalar
    from scalar.cli.progress import CurriculumView
    from scalar.experiments.sinks import JsonlSink, TensorBoardSink
    from scalar.llm.base import LLMError
    from scalar.rl.checkpoint import CheckpointError
    from scalar.rl.skeleton import NonFiniteError

    jaxcache.enable()
    mark_running(run)
    sinks = [JsonlSink(run), TensorBoardSink(run.path / "tb")]
    console.print(f"run directory: [bold]{run.path}[/]")
    _sigterm_as_interrupt()
    try:
        with CurriculumView(console) as view:
            library = train_scalar(cfg, run, sinks, view.update)
    except KeyboardInterrupt:
        run.set_status("interrupted", **progress_of(run))
        console.print(f"interrupted; resume with: scalar resume {run.path}")
        raise typer.Exit(130) from None
    except (CheckpointError, ValueError, NonFiniteError, LLMError) as err:  # bad library, NaN
        run.set_status("failed", error=str(err).splitlines()[0], **progress_of(run))
        fail(f"{run.path}: {str(err).splitlines()[0]}")
    except Exception as err:
        run.set_status("failed", error=f"{type(err).__name__}: {err}", **progress_of(run))
        raise
    finally:
        for sink in sinks:
            sink.close()
        run.release()
    for r in library.records:
        console.print(
            f"  {r.skill}({r.n}): {r.frames:,} frames, {r.wall_time_s:.0f}s, success "
            f"{r.success_rate:.1%}{'' if r.graduated else ' (budget spent)'}"
        )
    console.print(f"finished: {run.path}  (next: scalar eval {run.path})")


@app.command("train")
def train_cmd(
    env: str = typer.Option("classic", help="classic or craftax."),
    goal: str = typer.Option(..., help="Goal: an achievement (collect_diamond) or a skill name."),
    kb: Path | None = typer.Option(None, help="Knowledge base JSON (default: the bundled one)."),
    preset: str = typer.Option(
        "cpu", help="cpu, paper, or smoke (a minute or two; learns little)."
    ),
    frames_per_skill: int = typer.Option(2_000_000, help="Frame budget per skill (paper: 1e8)."),
    reset_prob: float = typer.Option(0.9, help="Frontier Checkpointing restore probability."),
    graduate_at: float = typer.Option(0.3, help="Success rate at which a skill graduates."),
    backbone: str = typer.Option(
        "fc", help="fc (SCALAR-FC) or trxl (SCALAR-TRXL: a shared Transformer-XL)."
    ),
    shared_layers: int | None = typer.Option(
        None, help="Hidden layers shared by all skills (0-3; default 1 for fc, 0 for trxl)."
    ),
    memory_restores: bool = typer.Option(
        True,
        "--memory-restores/--no-memory-restores",
        help="SCALAR-TRXL: restore the agent's memory with each frontier (off: empty memory).",
    ),
    num_envs: int | None = typer.Option(None, help="Override the preset's env count."),
    hidden: int | None = typer.Option(None, help="Override the preset's layer width."),
    overrides: list[str] = typer.Option(
        [], "--set", help="Override a PPO (or TRXL) config field, KEY=VALUE (repeatable)."
    ),
    seed: int = typer.Option(0, help="Random seed."),
    out: Path | None = typer.Option(None, help="Run directory (must not exist or be empty)."),
    analysis: bool = typer.Option(
        True, "--analysis/--no-analysis", help="Trajectory analysis (off: the ablation)."
    ),
    analysis_k: int = typer.Option(10, help="Successful executions per analysis (paper: 10)."),
    llm: str | None = typer.Option(
        None, help="none, openai:MODEL or anthropic:MODEL (default: none unless a key is set)."
    ),
    llm_base_url: str | None = typer.Option(None, help="OpenAI-compatible server URL."),
    llm_offline: bool = typer.Option(False, help="Replay from the LLM cache; never call."),
    llm_budget_usd: float | None = typer.Option(None, help="Refuse calls past this spend."),
    llm_cache: Path | None = typer.Option(None, help="LLM cache (default: RUN_DIR)."),
    llm_price_in: float | None = typer.Option(
        None, help="USD per 1M input tokens (a model the price table lacks)."
    ),
    llm_price_out: float | None = typer.Option(None, help="USD per 1M output tokens."),
    recipes: str | None = typer.Option(
        None, help=RECIPES_HELP + " The KB is not told: analysis must find the change."
    ),
    eval_every: int | None = typer.Option(
        None, help=EVAL_EVERY_HELP + " Default: --frames-per-skill / 8."
    ),
    eval_episodes: int = typer.Option(256, help="Fresh episodes per curve point."),
    seeds: int = typer.Option(
        1, help="Independent seeds (seed, seed+1, ...) into OUT/seed-K/; eval aggregates."
    ),
    max_skills: int = typer.Option(32, help="K_max: experts allocated (the KB's skills)."),
    total_frames: int | None = typer.Option(
        None,
        help="The whole run's budget (paper: 1e9): prerequisites take up to --frames-per-skill "
        "each, the goal what remains.",
    ),
    ephemeral_substitution: bool = typer.Option(
        True,
        "--ephemeral-substitution/--no-ephemeral-substitution",
        help="Appendix D.2: a skill that needs a table carries the wood and places its own "
        "(off: Place Table is a step of its own, the ablation).",
    ),
    reset_reserve: int = typer.Option(4, help=RESET_RESERVE_HELP),
    max_active: int | None = typer.Option(
        None,
        help="Routing bound: the most distinct skills a plan may route (default: the goal "
        "plan's + 2). Analysis that would grow the plan past it is refused; a larger bound "
        "costs routing padding.",
    ),
    checkpoint_every: int | None = typer.Option(
        None,
        help="Updates between mid-skill checkpoints (RUN_DIR/progress), so `scalar resume` "
        "loses at most that much of a long skill (default: about every 819k frames; 0: at "
        "skill boundaries only).",
    ),
    health_regain: bool = typer.Option(
        True,
        "--health-regain/--no-health-regain",
        help="A point of health regained pays back what losing it cost, as in Craftax's "
        "reward (off: losses only, how runs before it trained).",
    ),
    reshape_keeps_expert: bool = typer.Option(
        False,
        "--reshape-keeps-expert/--reshape-resets-expert",
        help="A revision of a skill's reward alone (survival shaping) trains on the same "
        "expert, or (the default) a fresh one as a restart does.",
    ),
    survival_review: str = typer.Option(
        "first",
        help="What a review of deaths from a need shapes: first (the need that ran out "
        "first) or exhausted (also every need at 0 at the end of a quarter of the failures).",
    ),
    train_experts: str = typer.Option(
        "plan",
        help="Experts an update trains: plan (every skill that acted, on its own samples, "
        "as the authors' code does) or target (the target's alone, the prerequisites' "
        "fixed; Appendix D; the update's cost no longer grows with the plan).",
    ),
) -> None:
    """Train SCALAR toward a goal: plan, train each skill with its prerequisites, graduate."""
    from scalar.algos.scalar.review import AnalysisConfig
    from scalar.analysis.symbolic_analyst import SURVIVAL_REVIEWS
    from scalar.experiments.rundir import RunDir, RunDirError

    if analysis_k <= 0:
        fail(f"--analysis-k must be > 0, got {analysis_k}")
    if survival_review not in SURVIVAL_REVIEWS:
        fail(
            f"--survival-review must be one of {', '.join(SURVIVAL_REVIEWS)}, got {survival_review!r}"
        )
    settings = llm_settings(
        llm, llm_base_url, llm_offline, llm_budget_usd, llm_cache, llm_price_in, llm_price_out
    )
    cfg = scalar_config(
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
        AnalysisConfig(enabled=analysis, k=analysis_k, survival_needs=survival_review),
        settings,
        backbone,
        tuple(overrides),
        memory_restores,
        recipes,
        eval_every,
        eval_episodes,
        max_skills,
        total_frames,
        ephemeral_substitution,
        reset_reserve,
        max_active,
        checkpoint_every,
        health_regain,
        reshape_keeps_expert,
        train_experts,
    )
    if seeds < 1:
        fail(f"--seeds must be >= 1, got {seeds}")
    if seeds > 1:
        from scalar.cli.seeds_cli import create_and_run

        return create_and_run(out or _default_out("scalar", env), seeds, cfg.to_dict())
    try:
        run = RunDir.create(out or _default_out("scalar", env), cfg.to_dict())
    except RunDirError as err:
        fail(str(err))
    _run_curriculum(cfg, run)


@app.command("resume")
def resume_cmd(
    run_dir: Path = typer.Argument(..., help="An interrupted run."),
    total_frames: int | None = typer.Option(
        None,
        "--total-frames",
        help="Extend a finished run to this many frames in all. SCALAR: its goal's expert "
        "trains on, with a fresh budget and lr schedule over what the new total leaves; "
        "a baseline: its schedules follow the new total from the update it reached.",
    ),
) -> None:
    """Continue an interrupted run from its latest checkpoint: a baseline's, or SCALAR's
    mid-skill checkpoint (else its last completed skill). With --total-frames, extend a
    finished run (a SCALAR run whose goal is below goal_success, or a baseline)."""
    from scalar.algos import entry
    from scalar.experiments.rundir import RunDir, RunDirError
    from scalar.experiments.seeds import is_seeds_dir
    from scalar.rl.algorithm import UnknownAlgorithmError

    if total_frames is not None and total_frames < 1:
        fail(f"--total-frames must be >= 1, got {total_frames}")
    if is_seeds_dir(run_dir):
        if total_frames is not None:
            fail(f"{run_dir}: --total-frames extends one run; extend each seed's run in it")
        from scalar.cli.seeds_cli import run_seeds

        return run_seeds(run_dir)
    try:
        run = RunDir.open(run_dir)
        config = run.config
        kind = entry(run.algo).kind
        if total_frames is not None:
            run.acquire()  # before the config changes: a live run is refused
            config = EXTEND[kind](run, config, total_frames)
        elif run.status.get("state") == "finished":
            fail(f"{run_dir} is already finished (--total-frames N extends it)")
        run.acquire()  # a live run (another process) is refused; a dead one resumes
        RESUME[kind](run, config)
    except (RunDirError, UnknownAlgorithmError) as err:
        fail(f"{run_dir}: cannot resume ({err})")


def _extended_scalar(run, config: dict, total_frames: int) -> dict:
    """config.json raised to ``total_frames`` (scalar.algos.scalar.extend), or exit 2."""
    from scalar.algos.scalar.extend import extend_config, extension_refusal
    from scalar.algos.scalar.run_config import TrainRunConfig

    try:
        refusal = extension_refusal(run, TrainRunConfig.from_dict(config), total_frames)
    except ValueError as err:
        refusal = str(err)
    _refuse_extension(run, total_frames, refusal)
    return extend_config(run, total_frames)


def _extended_baseline(run, config: dict, total_frames: int) -> dict:
    """config.json with ``frames`` raised to ``total_frames``, or exit 2: the baseline's
    schedules then follow the new total from the update it reached."""
    from dataclasses import replace

    from scalar.experiments.baseline import BaselineRunConfig
    from scalar.experiments.extend import budget_refusal, raise_budget

    try:
        cfg = BaselineRunConfig.from_dict(config)
        refusal = budget_refusal(run, cfg.frames, total_frames)
    except ValueError as err:
        refusal = str(err)
    _refuse_extension(run, total_frames, refusal)
    rewritten = replace(cfg, frames=total_frames).to_dict()
    return raise_budget(run, "frames", total_frames, rewritten)


def _refuse_extension(run, total_frames: int, refusal: str | None) -> None:
    if refusal is not None:
        run.release()
        fail(f"{run.path}: cannot extend to {total_frames:,} frames: {refusal}")


def _resume_baseline(run, config: dict) -> None:
    from scalar.experiments.baseline import BaselineRunConfig

    try:
        cfg = BaselineRunConfig.from_dict(config)
    except ValueError as err:
        run.release()
        fail(f"{run.path}: cannot resume ({err})")
    from scalar.cli.runs_cli import _run_baseline

    _run_baseline(cfg, run, resume=True)


def _resume_scalar(run, config: dict) -> None:
    from scalar.algos.scalar.run_config import TrainRunConfig

    try:
        cfg = TrainRunConfig.from_dict(config)
    except (KeyError, TypeError, ValueError) as err:
        run.release()
        fail(f"{run.path}: cannot resume ({err})")
    _run_curriculum(cfg, run)


RESUME = {"baseline": _resume_baseline, "skills": _resume_scalar}
"""How a run of each registry kind resumes."""
EXTEND = {"baseline": _extended_baseline, "skills": _extended_scalar}
"""How each kind's config takes a raised frame budget (``resume --total-frames``)."""


def _register_commands() -> None:
    """``scalar plan`` and ``scalar kb`` live with the skills layer; ``baseline`` and
    ``eval`` with the run commands; ``status`` alone; ``analyze``, ``history`` and
    ``bench`` with the commands that study a run or the machine."""
    from scalar.cli import experiment_cli, report_cli, runs_cli, skills_cli, status_cli, study_cli

    skills_cli.register(app)
    runs_cli.register(app)
    status_cli.register(app)
    study_cli.register(app)
    experiment_cli.register(app)
    report_cli.register(app)


_register_commands()


def main() -> None:
    from scalar import jaxcache

    try:  # the environment's settings, before any command creates or marks a run
        jaxcache.min_compile_secs()
    except ValueError as err:
        console.print(f"[bold red]error:[/] {err}", highlight=False, soft_wrap=True)
        raise SystemExit(2) from None
    app()


if __name__ == "__main__":
    main()
