"""``scalar experiment NAME``: one of the paper's tables or figures, every run behind it."""

from __future__ import annotations

from pathlib import Path

import typer

from scalar.cli.common import check_env, console, fail


def experiment_cmd(
    name: str = typer.Argument(
        ...,
        help="main, recipes, reset, graduation, sharing, experts, survival or analysis.",
    ),
    env: str = typer.Option("classic", help="classic or craftax."),
    scale: str = typer.Option(
        "cpu", help="smoke (minutes), cpu (a laptop hour or more) or paper (1e9 frames)."
    ),
    seeds: int | None = typer.Option(
        None, help="Seeds per cell (default: smoke 1, cpu 3, paper 5)."
    ),
    goal: str | None = typer.Option(
        None, help="Goal of its SCALAR runs (main: comma-separated goals); default per scale."
    ),
    kb: Path | None = typer.Option(
        None, help="Knowledge base of its SCALAR runs (default: bundled)."
    ),
    out: Path | None = typer.Option(
        None, help="Experiment directory (default: runs/exp-NAME-...)."
    ),
    frames_per_skill: int | None = typer.Option(
        None,
        help="Frames per skill of its SCALAR runs, instead of the scale's (cpu: 1M, survival 2M).",
    ),
    total_frames: int | None = typer.Option(
        None,
        help="Frames in all for each SCALAR run, the goal taking what remains "
        "(default: the scale's; paper 1e9, cpu none but for survival's 20M).",
    ),
    eval_every: int | None = typer.Option(
        None, help="A curve point every N frames in each run (0: no curves); default the scale's."
    ),
    executor: str = typer.Option("local", help="local (one run after another) or ray."),
    ray_address: str | None = typer.Option(
        None, help="Ray cluster to run on (ray: default, a local cluster on this machine)."
    ),
) -> None:
    """Run (or resume) one of the paper's experiments: its runs, results.json, table.md,
    table.csv and figures/ in one directory. A rerun skips what finished."""
    from scalar.experiments.paper import EXPERIMENTS, SCALES, Setting, experiment_scale
    from scalar.experiments.runner import ExperimentError, run_experiment

    check_env(env)
    if name not in EXPERIMENTS:
        fail(f"unknown experiment {name!r}; one of: {', '.join(EXPERIMENTS)}")
    if scale not in SCALES:
        fail(f"--scale must be one of {', '.join(SCALES)}, got {scale!r}")
    if executor not in ("local", "ray"):
        fail(f"--executor must be local or ray, got {executor!r}")
    if kb is not None and not kb.is_file():
        fail(f"--kb {kb}: no such file")
    if seeds is not None and seeds < 1:
        fail(f"--seeds must be >= 1, got {seeds}")
    if frames_per_skill is not None and frames_per_skill < 1:
        fail(f"--frames-per-skill must be >= 1, got {frames_per_skill}")
    if total_frames is not None and total_frames < 1:
        fail(f"--total-frames must be >= 1, got {total_frames}")
    if eval_every is not None and eval_every < 0:
        fail(f"--eval-every must be >= 0, got {eval_every}")
    sized = experiment_scale(
        name,
        scale,
        frames_per_skill=frames_per_skill,
        total_frames=total_frames,
        eval_every=eval_every,
    )
    setting = Setting(env, sized, goal, str(kb.absolute()) if kb else None)
    exp_dir = out or Path("runs") / f"exp-{name}-{env}-{scale}"
    console.print(f"experiment {name} ({EXPERIMENTS[name].title}) into {exp_dir}")
    try:
        results = run_experiment(
            name, setting, exp_dir, seeds, executor, ray_address, say=console.print
        )
    except ExperimentError as err:
        fail(str(err))
    console.print((exp_dir / "table.md").read_text())
    console.print(
        f"wrote {exp_dir}/results.json, table.md, table.csv and {len(results['figures'])} figure files"
    )


def register(app: typer.Typer) -> None:
    app.command("experiment")(experiment_cmd)
