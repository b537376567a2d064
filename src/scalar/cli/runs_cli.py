"""``scalar baseline`` and ``scalar eval``: train a registered baseline, evaluate any run.

Both reach algorithms through the registry (``scalar.algos``); how a run of each
registry kind is evaluated is the ``EVALUATE`` table.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import typer

from scalar.cli.common import (
    EVAL_EVERY_HELP,
    RECIPES_HELP,
    RESET_RESERVE_HELP,
    _default_out,
    _sigterm_as_interrupt,
    check_env,
    check_reset_reserve,
    console,
    fail,
    mark_running,
    parse_recipes,
)


def _algorithm_list(kind: str) -> str:
    from scalar.algos import REGISTRY

    return "; ".join(f"{name}: {e.summary}" for name, e in REGISTRY.items() if e.kind == kind)


LOG_FRAMES = 16_384
"""Default frames between metric records (one PPO update at the cpu preset)."""
CHECKPOINT_FRAMES = 819_200
"""Default frames between checkpoints (50 PPO updates at the cpu preset)."""


def _baseline_config(
    algo,
    env,
    frames,
    preset,
    num_envs,
    hidden,
    seed,
    checkpoint_every,
    settings,
    log_every=None,
    recipes=None,
    eval_every=None,
    eval_episodes=256,
    updates_per_call=0,
    reset_reserve=4,
):
    """Resolve the flags into a BaselineRunConfig, or fail with one line.

    Unset ``log_every`` / ``checkpoint_every`` (in updates) follow the frames an
    update covers, so an algorithm with tiny updates (PQN: one env step each) does
    not log or checkpoint thousands of times more often than PPO."""
    from scalar.algos import entry, get_algorithm
    from scalar.envs.craftax import EnvConfig
    from scalar.experiments.baseline import BaselineRunConfig
    from scalar.experiments.curves import default_eval_every
    from scalar.rl.algorithm import UnknownAlgorithmError, parse_setting
    from scalar.rl.config import derive

    check_env(env)
    try:
        if entry(algo).kind != "baseline":
            fail(f"{algo} is not a baseline; train it with `scalar train`")
        algorithm = get_algorithm(algo)
    except UnknownAlgorithmError as err:
        fail(str(err))
    if frames <= 0:
        fail(f"--frames must be > 0, got {frames}")
    if num_envs is not None and num_envs <= 0:
        fail(f"--num-envs must be > 0, got {num_envs}")
    for flag, value in (("--checkpoint-every", checkpoint_every), ("--log-every", log_every)):
        if value is not None and value <= 0:
            fail(f"{flag} must be > 0, got {value}")
    if eval_every is not None and eval_every < 0:
        fail(f"--eval-every must be >= 0 (0: no curves), got {eval_every}")
    if eval_episodes < 1:
        fail(f"--eval-episodes must be >= 1, got {eval_episodes}")
    if updates_per_call < 0:
        fail(f"--updates-per-call must be >= 0 (0: auto), got {updates_per_call}")
    try:
        overrides = dict(parse_setting(algorithm.config_type, s) for s in settings)
        config = algorithm.preset(preset, num_envs=num_envs, hidden=hidden, **overrides)
        per_update = derive(config, frames).frames_per_update
    except ValueError as err:
        fail(str(err))
    return BaselineRunConfig(
        algorithm.name,
        EnvConfig(name=env, recipes=recipes, reset_reserve=check_reset_reserve(reset_reserve)),
        config,
        frames,
        seed,
        log_every=log_every or -(-LOG_FRAMES // per_update),
        checkpoint_every=checkpoint_every or max(1, round(CHECKPOINT_FRAMES / per_update)),
        eval_every=default_eval_every(frames) if eval_every is None else eval_every,
        eval_episodes=eval_episodes,
        updates_per_call=updates_per_call,
    )


def baseline_cmd(
    algo: str = typer.Argument(..., help="Registered baseline (see above)."),
    env: str = typer.Option("classic", help="classic (Craftax-Classic) or craftax."),
    frames: int = typer.Option(2_000_000, help="Environment frames to train for."),
    preset: str = typer.Option(
        "cpu", help="Hyperparameter preset: cpu, paper, or smoke (a minute or two; learns little)."
    ),
    num_envs: int | None = typer.Option(None, help="Override the preset's env count."),
    hidden: int | None = typer.Option(None, help="Override the preset's layer width."),
    settings: list[str] = typer.Option(
        [], "--set", help="Override any config field, KEY=VALUE (repeatable): --set lr=1e-4."
    ),
    seed: int = typer.Option(0, help="Random seed."),
    out: Path | None = typer.Option(None, help="Run directory (must not exist or be empty)."),
    checkpoint_every: int | None = typer.Option(
        None, help="Updates between checkpoints (default: about every 819k frames)."
    ),
    log_every: int | None = typer.Option(
        None, help="Updates between metric records (default: about every 16k frames)."
    ),
    wandb: str | None = typer.Option(None, help="Also log to this wandb project."),
    recipes: str | None = typer.Option(None, help=RECIPES_HELP),
    eval_every: int | None = typer.Option(
        None, help=EVAL_EVERY_HELP + " Default: 16 points over --frames."
    ),
    eval_episodes: int = typer.Option(256, help="Fresh episodes per curve point."),
    seeds: int = typer.Option(
        1, help="Independent seeds (seed, seed+1, ...) into OUT/seed-K/; eval aggregates."
    ),
    vmap_seeds: bool = typer.Option(
        False, help="Train the --seeds in one program (vmap): what a GPU wants; N x memory."
    ),
    devices: int = typer.Option(
        0, help="Accelerators to split the envs over (0: all; resume uses all)."
    ),
    updates_per_call: int = typer.Option(
        0,
        help="Updates per jitted call, metrics kept on device between them "
        "(0: 1 on the CPU, 8 on an accelerator).",
    ),
    reset_reserve: int = typer.Option(4, help=RESET_RESERVE_HELP),
) -> None:
    from scalar.experiments.rundir import RunDir, RunDirError

    check_env(env)
    cfg = _baseline_config(
        algo,
        env,
        frames,
        preset,
        num_envs,
        hidden,
        seed,
        checkpoint_every,
        settings,
        log_every,
        parse_recipes(recipes, env),
        eval_every,
        eval_episodes,
        updates_per_call,
        reset_reserve,
    )
    if seeds < 1:
        fail(f"--seeds must be >= 1, got {seeds}")
    if seeds > 1:
        from scalar.cli.seeds_cli import create_and_run

        where = out or _default_out(cfg.algo, env)
        return create_and_run(where, seeds, cfg.to_dict(), vmap=vmap_seeds)
    if vmap_seeds:
        fail("--vmap-seeds needs --seeds N with N > 1")
    try:
        run = RunDir.create(out or _default_out(cfg.algo, env), cfg.to_dict())
    except RunDirError as err:
        fail(str(err))
    _run_baseline(cfg, run, wandb=wandb, devices=devices)


def _run_baseline(
    cfg, run, wandb: str | None = None, resume: bool = False, devices: int = 0
) -> None:
    _run_baselines([(cfg, run)], wandb, resume, devices)


def _run_baselines(runs, wandb: str | None = None, resume: bool = False, devices: int = 0) -> None:
    """Train one run, or several seeds of one config in one program (``--vmap-seeds``)."""
    from scalar import jaxcache
    from scalar.cli.progress import TrainProgress
    from scalar.experiments.baseline import train_baseline_seeds
    from scalar.experiments.sinks import JsonlSink, TensorBoardSink, WandbSink
    from scalar.rl.checkpoint import CheckpointError
    from scalar.rl.skeleton import NonFiniteError

    jaxcache.enable()
    sinks = []
    for cfg, run in runs:
        if resume:
            mark_running(run)
        seed_sinks = [JsonlSink(run), TensorBoardSink(run.path / "tb")]
        if wandb:
            seed_sinks.append(WandbSink(wandb, cfg.to_dict(), run.path))
        sinks.append(seed_sinks)
    cfg, first = runs[0]
    where = ", ".join(str(run.path) for _, run in runs)
    together = f" ({len(runs)} seeds in one program)" if len(runs) > 1 else ""
    console.print(f"{cfg.algo} run directory{together}: [bold]{where}[/]")
    progress = TrainProgress(cfg.to_dict()["derived"]["total_frames"], console)
    _sigterm_as_interrupt()
    try:
        with progress:
            train_baseline_seeds(runs, sinks, progress.update, resume=resume, devices=devices)
    except KeyboardInterrupt:
        from scalar.experiments.seeds import is_seeds_dir

        # seeds trained in one program resume together, from their seeds directory
        whole = first.path.parent if len(runs) > 1 and is_seeds_dir(first.path.parent) else None
        console.print(
            f"interrupted; checkpoint saved; resume with: scalar resume {whole or first.path}"
        )
        raise typer.Exit(130) from None
    except (CheckpointError, NonFiniteError, ValueError) as err:
        fail(f"{first.path}: {str(err).splitlines()[0]}")
    finally:
        for seed_sinks in sinks:
            for sink in seed_sinks:
                sink.close()
        for _, run in runs:
            run.release()
    console.print(f"finished: {where}  (next: scalar eval {first.path})")


def eval_cmd(
    run_dir: Path | None = typer.Argument(None, help="A finished run directory."),
    episodes: int = typer.Option(256, help="Fresh episodes to run to their end."),
    seed: int = typer.Option(12345, help="Evaluation seed (worlds differ from training)."),
    max_steps: int | None = typer.Option(None, help="Cap episode length (default: the game's)."),
    random_policy: bool = typer.Option(
        False, "--random", help="Evaluate a uniform-random policy instead (needs --env)."
    ),
    env: str = typer.Option("classic", help="Env for --random."),
    out: Path | None = typer.Option(
        None, help="Where to write the JSON (default RUN_DIR/eval.json)."
    ),
    recipes: str | None = typer.Option(
        None, help=RECIPES_HELP + " Default: the recipes the run trained with."
    ),
) -> None:
    """Evaluate a saved policy: per-achievement success rate (with SE) and episode length."""
    if episodes < 1:
        fail(f"--episodes must be >= 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        fail(f"--max-steps must be >= 1, got {max_steps}")
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        where = "is a directory" if out.is_dir() else "is in a directory that does not exist"
        fail(f"--out {out} {where}; give a file name such as eval.json")
    from scalar.algos import entry
    from scalar.experiments.rundir import RunDir, RunDirError
    from scalar.rl.algorithm import UnknownAlgorithmError

    if random_policy:
        check_env(env)
        return _eval_random(env, episodes, seed, max_steps, out, parse_recipes(recipes, env))
    if run_dir is None:
        fail("give a RUN_DIR to evaluate, or --random --env ENV")
    from scalar.experiments.seeds import is_seeds_dir, read_seeds

    if is_seeds_dir(run_dir):
        from scalar.cli.seeds_cli import eval_seeds

        try:
            game = read_seeds(run_dir)["config"].get("env", {}).get("name", "classic")
        except (RunDirError, AttributeError) as err:
            fail(str(err))
        changed = _Recipes(recipes is not None, parse_recipes(recipes, game))
        return eval_seeds(run_dir, episodes, seed, max_steps, out, changed)
    try:
        opened = RunDir.open(run_dir)
        kind = entry(opened.algo).kind
        run_env = opened.config.get("env", {}).get("name", "classic")
    except (RunDirError, UnknownAlgorithmError, AttributeError) as err:
        fail(str(err))
    changed = _Recipes(recipes is not None, parse_recipes(recipes, run_env))
    EVALUATE[kind](opened, episodes, seed, max_steps, out, changed)


def _run_eval(env_cfg, policy_of, params, name, episodes, seed, max_steps, target) -> None:
    from scalar import jaxcache
    from scalar.cli.progress import EvalProgress, print_eval_table
    from scalar.experiments.evaluate import Evaluator
    from scalar.experiments.rundir import write_json_atomic

    jaxcache.enable()
    with EvalProgress(episodes, console) as bar:
        # the parameters are an argument: every checkpoint shares the compiled program
        evaluator = Evaluator(env_cfg, policy_of, name, episodes, max_steps)
        result = evaluator(params, seed, progress=bar.update)
    print_eval_table(result)
    if target:
        write_json_atomic(Path(target), result.to_dict())
        console.print(f"wrote {target}")
    else:
        sys.stdout.write(json.dumps(result.to_dict()) + "\n")


class _Recipes(NamedTuple):
    """``--recipes`` on eval: whether it was given, and what it names."""

    given: bool
    recipes: object

    def apply(self, env_cfg):
        return replace(env_cfg, recipes=self.recipes) if self.given else env_cfg


def eval_file(changed) -> str:
    """eval.json, or eval-VARIANT.json for an evaluation under --recipes (so the game's
    own evaluation is kept beside it: the before and after of online adaptation)."""
    if changed is None or not changed.given:
        return "eval.json"
    return f"eval-{changed.recipes.name if changed.recipes is not None else 'game'}.json"


def _eval_random(env, episodes, seed, max_steps, out, recipes=None) -> None:
    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.experiments.evaluate import random_policy

    env_cfg = EnvConfig(name=env, recipes=recipes)
    policy = random_policy(CraftaxEnv(env_cfg).num_actions)
    _run_eval(env_cfg, lambda _: policy, (), "random", episodes, seed, max_steps, out)


def _eval_baseline(run, episodes, seed, max_steps, out, changed=None) -> None:
    from scalar.experiments.rundir import RunDirError
    from scalar.rl.checkpoint import CheckpointError, load_saved_policy

    try:
        policy_of, params, env_cfg, meta = load_saved_policy(run.require_finished())
    except (RunDirError, CheckpointError) as err:
        fail(str(err))
    name = f"{meta['algo']}@{meta.get('frames', '?')}"
    env_cfg = changed.apply(env_cfg) if changed else env_cfg
    target = out or run.path / eval_file(changed)
    _run_eval(env_cfg, policy_of, params, name, episodes, seed, max_steps, target)


def _eval_scalar(run, episodes, seed, max_steps, out, changed=None) -> None:
    from scalar import jaxcache
    from scalar.algos.scalar.evaluate import evaluate_scalar
    from scalar.algos.scalar.library import load_library
    from scalar.algos.scalar.run_config import TrainRunConfig
    from scalar.cli.progress import EvalProgress, print_scalar_eval
    from scalar.experiments.rundir import write_json_atomic
    from scalar.rl.checkpoint import CheckpointError

    if run.status.get("state") != "finished":
        fail(f"{run.path} is not a finished run (status: {run.status.get('state')})")
    try:
        cfg = TrainRunConfig.from_dict(run.config)
    except ValueError as err:
        fail(f"{run.path}: {err}")
    try:
        library = load_library(run.path / "library")
    except CheckpointError as err:
        fail(str(err))
    jaxcache.enable()
    with EvalProgress(episodes, console) as bar:
        result = evaluate_scalar(
            library,
            changed.apply(cfg.env) if changed else cfg.env,
            cfg.goal,
            cfg.scalar.max_plan,
            episodes,
            seed,
            max_steps,
            progress=bar.update,
            merge_ephemeral=cfg.ephemeral_substitution,
        )
    print_scalar_eval(result)
    target = Path(out) if out else run.path / eval_file(changed)
    write_json_atomic(target, result)
    console.print(f"wrote {target}")


EVALUATE = {"baseline": _eval_baseline, "skills": _eval_scalar}
"""How a finished run of each registry kind is evaluated."""


def register(app: typer.Typer) -> None:
    """Add ``baseline`` and ``eval`` to ``app``."""
    help_text = "Train a baseline agent. ALGO is one of: " + _algorithm_list("baseline")
    app.command("baseline", help=help_text)(baseline_cmd)
    app.command("eval")(eval_cmd)
