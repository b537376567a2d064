"""``scalar analyze``, ``scalar history`` and ``scalar bench``: studying a trained run
(analysis after training, the counts it corrected) and the machine (throughput)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console

from scalar.cli.common import RECIPES_HELP, check_env, console, fail, parse_recipes


def analyze_cmd(
    run_dir: Path = typer.Argument(..., help="A SCALAR run with trained skills."),
    rounds: int = typer.Option(4, help="Recording rounds of the plan (256 steps each)."),
    seed: int = typer.Option(0, help="Seed of the recorded worlds."),
    recipes: str | None = typer.Option(
        None, help=RECIPES_HELP + " Record in this changed game (default: the run's recipes)."
    ),
) -> None:
    """Trajectory analysis after training (online adaptation): revise the library's specs
    from executions, then replan; with --recipes, in a game whose recipes changed."""
    from scalar import jaxcache
    from scalar.algos import entry
    from scalar.algos.scalar.adapt import analyze_run
    from scalar.experiments.rundir import RunDir, RunDirError
    from scalar.llm.base import LLMError

    if rounds <= 0:
        fail(f"--rounds must be > 0, got {rounds}")
    try:
        run = RunDir.open(run_dir)
        if entry(run.algo).kind != "skills":
            fail(f"{run_dir} is not a SCALAR run (algo: {run.algo}); analysis reviews skills")
        game = run.config.get("env", {}).get("name", "classic")
        changed = {"recipes": parse_recipes(recipes, game)} if recipes is not None else {}
        if not (run.path / "library" / "meta.json").is_file():
            fail(f"{run_dir} has no skill library yet")
        jaxcache.enable()
        run.acquire()  # analysis rewrites the library: not while the run trains
        try:
            revisions = analyze_run(run, rounds=rounds, seed=seed, **changed)
        finally:
            run.release()
    except (RunDirError, ValueError, LLMError) as err:
        fail(str(err).splitlines()[0])
    if not revisions:
        console.print("every analysed skill matches its executions; the library is unchanged")
    for revision in revisions:
        console.print(f"{revision.spec.skill_name}: " + "; ".join(revision.reasons), soft_wrap=True)
    if revisions:
        console.print(f"library KB updated; versions in {run_dir / 'specs'}")


def history_cmd(run_dir: Path = typer.Argument(..., help="A SCALAR run directory.")) -> None:
    """The counts trajectory analysis corrected in a run, before and after (cf. Figure 3)."""
    from rich.table import Table

    from scalar.algos import UnknownAlgorithmError, entry
    from scalar.algos.scalar.spec_history import count_changes, goal_plans, held_back
    from scalar.experiments.rundir import RunDir, RunDirError

    try:
        run = RunDir.open(run_dir)  # a run directory whose config and status are readable
        if entry(run.algo).kind != "skills":
            fail(f"{run_dir} is not a SCALAR run (algo: {run.algo}); history lists skill specs")
    except (RunDirError, UnknownAlgorithmError) as err:
        fail(f"{run_dir}: {err}" if isinstance(err, UnknownAlgorithmError) else str(err))
    skipped: list[str] = []
    rows = count_changes(run_dir, skipped)
    if skipped:
        console.print(
            f"skipped {len(skipped)} unreadable version(s) in {run_dir / 'specs'}: "
            + ", ".join(skipped[:5])
            + (" ..." if len(skipped) > 5 else ""),
            soft_wrap=True,
        )
    plans = goal_plans(run_dir)
    if plans is not None:
        before, after = plans
        same = " (unchanged)" if before == after else ""
        labels = ("goal plan with the starting KB:", f"goal plan as trained{same}:")
        for label, plan in zip(labels, (before, after), strict=True):
            console.print(f"{label} " + " -> ".join(plan), soft_wrap=True)
    for line in held_back(run_dir):
        console.print(f"held back: {line}", soft_wrap=True)
    if not rows:
        console.print(f"no spec was revised in {run_dir}")
        return
    table = Table(title=f"spec revisions in {run_dir}")
    for column in ("skill", "v", "field", "factor", "before", "after", "analyst", "evidence"):
        table.add_column(column)
    for r in rows:
        table.add_row(
            r.skill,
            str(r.version),
            r.field,
            r.factor,
            r.before or "-",
            r.after or "-",
            r.analyst,
            r.evidence,
        )
    Console(width=None if sys.stdout.isatty() else 160).print(table)


def bench_cmd(
    env: str = typer.Option("classic", help="classic or craftax."),
    num_envs: list[int] = typer.Option([1024], help="Env counts (repeat the flag for several)."),
    hidden: int = typer.Option(512, help="PPO-FC layer width."),
    steps: int = typer.Option(32, help="Steps per timed call."),
    rounds: int = typer.Option(5, help="Timed rounds (median reported)."),
    algo: list[str] = typer.Option(
        ["ppo-fc"], help="Baselines whose training update to time (repeatable)."
    ),
    no_ppo: bool = typer.Option(False, help="Time the env variants only (no training)."),
    scalar: bool = typer.Option(
        False, "--scalar", help="Also SCALAR training / PPO-FC with envs over 1, 4, 8, 16 skills."
    ),
    train_experts: list[str] = typer.Option(
        ["plan"],
        help="With --scalar: the update rules to time (repeatable; plan, target), as "
        "`train --train-experts`.",
    ),
    out: Path | None = typer.Option(None, help="Also write results as JSON."),
) -> None:
    """Steps per second of raw Craftax, our wrapped env and PPO-FC training; prints ratios."""
    check_env(env)
    if any(n <= 0 for n in num_envs) or steps <= 0 or rounds <= 0 or hidden <= 0:
        fail("--num-envs, --steps, --rounds and --hidden must be > 0")
    from scalar.algos.scalar.learner import TRAIN_EXPERTS

    if bad := [r for r in train_experts if r not in TRAIN_EXPERTS]:
        fail(f"--train-experts must be among {', '.join(TRAIN_EXPERTS)}, got {bad[0]!r}")
    from scalar import jaxcache
    from scalar.cli.progress import print_bench, print_scalar_bench
    from scalar.experiments.bench import run_bench, run_scalar_bench

    jaxcache.enable()
    results = []
    for n in num_envs:
        console.print(f"[bold]{env}[/], {n} envs, width {hidden}")
        algos = () if no_ppo else tuple(algo)
        res = run_bench(env, n, hidden, steps, rounds, algos, log=console.print)
        print_bench(res)
        results.append(res.to_dict())
        if scalar:
            sres = run_scalar_bench(
                env,
                n,
                hidden,
                steps,
                rounds=rounds,
                log=console.print,
                train_experts=tuple(dict.fromkeys(train_experts)),
            )
            print_scalar_bench(sres)
            results.append(sres)
    if out:
        out.write_text(json.dumps(results, indent=2))


def register(app: typer.Typer) -> None:
    """Add ``analyze``, ``history`` and ``bench`` to ``app``."""
    app.command("analyze")(analyze_cmd)
    app.command("history")(history_cmd)
    app.command("bench")(bench_cmd)
