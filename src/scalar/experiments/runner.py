"""Run an experiment's cells into EXP_DIR: create, resume or skip each, evaluate, collect.

Each cell is one run directory (a seeds directory for ``--seeds N > 1``) under
``EXP_DIR/runs/<key>``, made and finished by the ``scalar`` command itself in a child
process (``python -m scalar``), so a crash of one run never takes the experiment
down, and what a cell does is exactly what its command line does by hand:

- absent: ``scalar train|baseline ... --seeds N --out DIR``;
- unfinished (interrupted, crashed, killed): ``scalar resume DIR``;
- finished: skipped;
- then ``scalar eval DIR`` unless its ``eval.json`` is newer than the run.

A command that fails is followed by at most ``attempts - 1`` resumes. The experiment
writes ``EXP_DIR/experiment.json`` (what was asked), ``results.json`` (every cell's
rates), the tables and the figures.

Executors: ``local`` runs the cells one after another on this machine. ``ray`` makes
each cell one Ray task with its resources declared (CPUs, GPUs) on the cluster at
``--ray-address`` (or a local one): cells run where Ray places them, on a shared
filesystem, and a task that dies is retried by Ray and resumes from its run directory.
Baselines at equal frames run after the cells they match.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

from scalar.experiments.paper import EXPERIMENTS, Cell, Experiment, Setting
from scalar.experiments.rundir import RunDirError, write_json_atomic
from scalar.experiments.seeds import is_seeds_dir, read_seeds

Say = Callable[[str], None]


class ExperimentError(RuntimeError):
    """An experiment that cannot go on; the message is one line."""


# -- the state of a cell's directory ----------------------------------------------------
def _status(path: Path) -> str | None:
    try:
        return json.loads((path / "status.json").read_text()).get("state")
    except (OSError, ValueError, AttributeError):
        return None


def run_dirs(path: Path) -> list[Path]:
    """The run directories of a cell: its seeds, or itself."""
    if is_seeds_dir(path):
        return [path / f"seed-{k}" for k in range(len(read_seeds(path)["seeds"]))]
    return [path]


def cell_state(path: Path) -> str:
    """absent, finished or unfinished."""
    if not path.exists() or not any(path.iterdir()):
        return "absent"
    states = [_status(d) for d in run_dirs(path)]
    return "finished" if all(s == "finished" for s in states) else "unfinished"


def evaluated(path: Path) -> bool:
    """eval.json exists and is newer than every run's status."""
    target = path / "eval.json"
    if not target.is_file():
        return False
    stamps = [
        (d / "status.json").stat().st_mtime for d in run_dirs(path) if (d / "status.json").exists()
    ]
    return target.stat().st_mtime >= max(stamps, default=0.0)


def mean_frames(path: Path) -> int:
    frames = []
    for d in run_dirs(path):
        try:
            frames.append(int(json.loads((d / "status.json").read_text())["frames"]))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    if not frames:
        raise ExperimentError(f"{path}: no finished run to match frames with")
    return int(sum(frames) / len(frames))


# -- running one cell -------------------------------------------------------------------
def scalar_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "scalar", *args]


def run_cell(
    cell: Cell,
    exp_dir: Path,
    seeds: int,
    eval_argv: Sequence[str],
    attempts: int = 3,
    say: Say = print,
) -> dict:
    """Bring one cell to finished and evaluated; returns what happened."""
    path = exp_dir / "runs" / cell.key
    log = exp_dir / "logs" / (cell.key.replace("/", "__") + ".log")
    log.parent.mkdir(parents=True, exist_ok=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    state = cell_state(path)
    commands = 0
    for _ in range(attempts):
        if state == "finished":
            break
        argv = list(cell.argv)
        if cell.frames_like is not None:
            argv += ["--frames", str(mean_frames(exp_dir / "runs" / cell.frames_like))]
        if state == "absent":
            command = scalar_command(*argv, "--seeds", str(seeds), "--out", str(path))
        else:
            command = scalar_command("resume", str(path))
        say(f"{cell.key}: {'start' if state == 'absent' else 'resume'}")
        commands += 1
        _call(command, log)
        state = cell_state(path)
    if state != "finished":
        raise ExperimentError(f"{cell.key}: not finished after {commands} tries; see {log}")
    if not evaluated(path):
        say(f"{cell.key}: evaluate")
        code = _call(scalar_command("eval", str(path), *eval_argv, *cell.eval_argv), log)
        if code != 0 or not (path / "eval.json").is_file():
            raise ExperimentError(f"{cell.key}: evaluation failed; see {log}")
    return {
        "key": cell.key,
        "state": state,
        "commands": commands,
        "wall_s": time.perf_counter() - began,
    }


def _call(command: list[str], log: Path) -> int:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("a") as out:
        out.write(f"$ {' '.join(command[2:])}\n")
        out.flush()
        return subprocess.call(command, stdout=out, stderr=subprocess.STDOUT, env=env)


# -- executors --------------------------------------------------------------------------
def waves(cells: Sequence[Cell]) -> list[list[Cell]]:
    """Cells with no dependency first, then those that match another cell's frames."""
    first = [c for c in cells if c.frames_like is None]
    second = [c for c in cells if c.frames_like is not None]
    return [w for w in (first, second) if w]


def run_local(cells, exp_dir, seeds, eval_argv, say: Say = print) -> list[dict]:
    done = []
    for wave in waves(cells):
        for cell in wave:
            done.append(run_cell(cell, exp_dir, seeds, eval_argv, say=say))
            say(f"{cell.key}: done ({done[-1]['wall_s']:.0f} s)")
    return done


def run_ray(cells, exp_dir, seeds, eval_argv, address: str | None, say: Say = print) -> list[dict]:
    """One Ray task per cell, with its CPUs and GPUs; Ray retries a task that dies and
    the retry resumes the cell's run directory."""
    try:
        import ray
    except ImportError:
        raise ExperimentError("--executor ray needs Ray: pip install 'scalar[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(max_retries=2, retry_exceptions=True)(_ray_cell)
        done = []
        for wave in waves(cells):
            refs = {
                task.options(num_cpus=c.cpus, num_gpus=c.gpus).remote(
                    asdict(c), str(exp_dir), seeds, list(eval_argv)
                ): c
                for c in wave
            }
            for ref, cell in refs.items():
                try:
                    done.append(ray.get(ref))
                except Exception as err:  # noqa: BLE001 - a task's failure, reported by key
                    raise ExperimentError(f"{cell.key}: {str(err).splitlines()[-1]}") from None
                say(f"{cell.key}: done on Ray ({done[-1]['wall_s']:.0f} s)")
        return done
    finally:
        if started:
            ray.shutdown()


def _ray_cell(cell: dict, exp_dir: str, seeds: int, eval_argv: list[str]) -> dict:
    cell["argv"] = tuple(cell["argv"])
    cell["eval_argv"] = tuple(cell["eval_argv"])
    return run_cell(Cell(**cell), Path(exp_dir), seeds, eval_argv, say=lambda _: None)


# -- the experiment ---------------------------------------------------------------------
def experiment_spec(exp: Experiment, setting: Setting, seeds: int, cells: list[Cell]) -> dict:
    return {
        "experiment": exp.name,
        "title": exp.title,
        "env": setting.env,
        "scale": setting.scale.name,
        "goal": setting.goal,
        "kb": setting.kb,
        "seeds": seeds,
        "frames_per_skill": setting.scale.frames_per_skill,
        "total_frames": setting.scale.total_frames,
        "eval_every": setting.scale.eval_every,
        "cells": [asdict(c) for c in cells],
    }


SPEC_KEYS = ("experiment", "env", "scale", "goal", "kb", "seeds")
SIZE_KEYS = ("frames_per_skill", "total_frames", "eval_every")
"""What a rerun must ask for as the experiment directory's ``experiment.json`` did."""


def check_spec(exp_dir: Path, spec: dict) -> None:
    """A rerun must ask for the same experiment as the one EXP_DIR holds."""
    path = exp_dir / "experiment.json"
    if not path.exists():
        if exp_dir.exists() and any(exp_dir.iterdir()):
            raise ExperimentError(f"{exp_dir} holds something that is not an experiment")
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ExperimentError(f"{path}: unreadable ({err})") from None
    for key in (*SPEC_KEYS, *SIZE_KEYS):
        if key in SIZE_KEYS and not (isinstance(old, dict) and key in old):
            continue  # an experiment.json from before the sizes became flags
        if not isinstance(old, dict) or old.get(key) != spec[key]:
            was = old.get(key) if isinstance(old, dict) else None
            raise ExperimentError(
                f"{exp_dir} is experiment {old.get('experiment') if isinstance(old, dict) else '?'} "
                f"with {key}={was!r}, not {spec[key]!r}; choose another --out"
            )


def run_experiment(
    name: str,
    setting: Setting,
    exp_dir: Path,
    seeds: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    say: Say = print,
) -> dict:
    """Run (or resume) experiment ``name`` into ``exp_dir``; returns results.json."""
    from scalar.experiments.figures import write_figures
    from scalar.experiments.tables import collect, write_tables

    if name not in EXPERIMENTS:
        raise ExperimentError(f"unknown experiment {name!r}; one of: {', '.join(EXPERIMENTS)}")
    exp = EXPERIMENTS[name]
    seeds = setting.scale.seeds if seeds is None else seeds
    if seeds < 1:
        raise ExperimentError(f"--seeds must be >= 1, got {seeds}")
    cells = exp.cells(setting)
    spec = experiment_spec(exp, setting, seeds, cells)
    check_spec(exp_dir, spec)
    exp_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(exp_dir / "experiment.json", spec)
    eval_argv = ["--episodes", str(setting.scale.eval_episodes)]
    if setting.scale.eval_max_steps:
        eval_argv += ["--max-steps", str(setting.scale.eval_max_steps)]
    began = time.perf_counter()
    try:
        if executor == "local":
            done = run_local(cells, exp_dir, seeds, eval_argv, say)
        elif executor == "ray":
            done = run_ray(cells, exp_dir, seeds, eval_argv, ray_address, say)
        else:
            raise ExperimentError(f"--executor must be local or ray, got {executor!r}")
    except RunDirError as err:
        raise ExperimentError(str(err)) from None
    results = collect(exp, spec, exp_dir)
    results["wall_s"] = time.perf_counter() - began
    results["cell_runs"] = done
    write_tables(results, exp_dir)
    write_figures(results, exp_dir)
    write_json_atomic(exp_dir / "results.json", results)
    return results
