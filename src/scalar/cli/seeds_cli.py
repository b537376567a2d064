"""``--seeds N``: train, resume and evaluate the seeds of a seeds directory in order."""

from __future__ import annotations

from pathlib import Path

from scalar.cli.common import console, fail


def _start(kind: str, config: dict, run) -> None:
    if kind == "baseline":
        from scalar.cli.runs_cli import _run_baseline
        from scalar.experiments.baseline import BaselineRunConfig

        _run_baseline(BaselineRunConfig.from_dict(config), run)
    else:
        from scalar.algos.scalar.run_config import TrainRunConfig
        from scalar.cli.main import _run_curriculum

        _run_curriculum(TrainRunConfig.from_dict(config), run)


def create_and_run(path: Path, count: int, config: dict, vmap: bool = False) -> None:
    """A new seeds directory at ``path``; then every seed trains in turn (or, with
    ``vmap``, all of them in one program)."""
    from scalar.experiments.rundir import RunDirError
    from scalar.experiments.seeds import create_seeds_dir

    try:
        create_seeds_dir(path, count, config, vmap)
    except RunDirError as err:
        fail(str(err))
    console.print(f"{count} seeds in [bold]{path}[/] (seed-0 ... seed-{count - 1})")
    run_seeds(path)


def run_seeds(path: Path) -> None:
    """Train every seed not yet finished: resume the begun ones, start the rest."""
    from scalar.algos import entry
    from scalar.cli.main import RESUME
    from scalar.experiments.rundir import RunDir, RunDirError
    from scalar.experiments.seeds import read_seeds, seed_runs
    from scalar.rl.algorithm import UnknownAlgorithmError

    try:
        seeds = seed_runs(path)
        kind = entry(seeds[0][2].get("algo", "?")).kind
        together = read_seeds(path).get("vmap") and kind == "baseline"
    except (RunDirError, UnknownAlgorithmError) as err:
        fail(str(err))
    if together and _run_together(seeds):
        console.print(f"all {len(seeds)} seeds finished: {path}  (next: scalar eval {path})")
        return
    for seed, run_dir, config in seeds:
        try:
            if (run_dir / "config.json").is_file():
                run = RunDir.open(run_dir)
                if run.status.get("state") == "finished":
                    console.print(f"{run_dir.name} (seed {seed}): finished, skipped")
                    continue
                run.acquire()
                console.print(f"{run_dir.name} (seed {seed}): resuming")
                RESUME[kind](run, run.config)
            else:
                console.print(f"{run_dir.name} (seed {seed}): starting")
                _start(kind, config, RunDir.create(run_dir, config))
        except RunDirError as err:
            fail(f"{run_dir}: {err}")
    console.print(f"all {len(seeds)} seeds finished: {path}  (next: scalar eval {path})")


def _run_together(seeds) -> bool:
    """Train the unfinished seeds in one program; False when they cannot share one
    (some begun and some not), and they then go one by one."""
    from scalar.cli.runs_cli import _run_baselines
    from scalar.experiments.baseline import BaselineRunConfig
    from scalar.experiments.rundir import RunDir, RunDirError

    begun = [(run_dir / "config.json").is_file() for _, run_dir, _ in seeds]
    if any(begun) and not all(begun):
        return False
    try:
        if not any(begun):
            runs = [RunDir.create(run_dir, config) for _, run_dir, config in seeds]
        else:
            runs = [RunDir.open(run_dir) for _, run_dir, _ in seeds]
            runs = [r for r in runs if r.status.get("state") != "finished"]
            if not runs:
                return True
            for run in runs:
                run.acquire()
        cfgs = [BaselineRunConfig.from_dict(run.config) for run in runs]
    except (RunDirError, ValueError) as err:
        fail(str(err).splitlines()[0])
    _run_baselines(list(zip(cfgs, runs)), resume=any(begun))
    return True


def eval_seeds(path: Path, episodes: int, seed: int, max_steps, out, changed) -> None:
    """Evaluate every seed into its eval.json, then aggregate them into ``out``."""
    import json

    from scalar.algos import entry
    from scalar.cli.progress import print_seed_table
    from scalar.cli.runs_cli import EVALUATE, eval_file
    from scalar.experiments.rundir import RunDir, RunDirError, write_json_atomic
    from scalar.experiments.seeds import aggregate, seed_runs
    from scalar.rl.algorithm import UnknownAlgorithmError

    try:
        seeds = seed_runs(path)
        runs = [RunDir.open(run_dir) for _, run_dir, _ in seeds]
        kind = entry(runs[0].algo).kind
        unfinished = [r.path.name for r in runs if r.status.get("state") != "finished"]
    except (RunDirError, UnknownAlgorithmError) as err:
        fail(str(err))
    if unfinished:
        fail(f"{path}: seeds not finished ({', '.join(unfinished)}); run scalar resume {path}")
    name = eval_file(changed)
    results = []
    for run in runs:
        target = run.path / name
        console.print(f"[bold]{run.path.name}[/]")
        EVALUATE[kind](run, episodes, seed, max_steps, target, changed)
        results.append(json.loads(target.read_text()))
    summary = aggregate(results, [s for s, _, _ in seeds])
    target = Path(out) if out else path / name
    write_json_atomic(target, summary)
    print_seed_table(summary)
    console.print(f"wrote {target}")
