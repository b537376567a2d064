"""Independent seeds of one run: RUN_DIR/seed-K/ beside RUN_DIR/seeds.json.

``--seeds N`` on ``scalar baseline`` and ``scalar train`` makes RUN_DIR a seeds
directory. ``seeds.json`` holds the base config (seed K trains with ``seed + K``), so
``scalar resume RUN_DIR`` can finish the seeds in order, starting the ones that never
began. ``scalar eval RUN_DIR`` evaluates every seed into its own ``eval.json`` and
aggregates them here: the mean ± SE across seeds, and rliable's interquartile mean
(IQM) with a stratified-bootstrap confidence interval, for every rate.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from scalar.experiments.rundir import RunDirError, write_json_atomic

SEEDS_FILE = "seeds.json"


def is_seeds_dir(path: Path) -> bool:
    return (Path(path) / SEEDS_FILE).is_file()


def create_seeds_dir(path: Path, count: int, config: dict, vmap: bool = False) -> Path:
    """A new seeds directory for ``count`` seeds of ``config`` (a run's config.json);
    ``vmap``: a baseline's seeds train in one program."""
    path = Path(path)
    if count < 1:
        raise RunDirError(f"--seeds must be >= 1, got {count}")
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise RunDirError(f"{path} already exists and is not empty")
    path.mkdir(parents=True, exist_ok=True)
    base = int(config.get("seed", 0))
    spec = {"kind": "seeds", "count": count, "seeds": [base + k for k in range(count)]}
    spec["vmap"] = bool(vmap)
    write_json_atomic(path / SEEDS_FILE, spec | {"config": config})
    return path


def read_seeds(path: Path) -> dict:
    try:
        spec = json.loads((Path(path) / SEEDS_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RunDirError(f"{path}/{SEEDS_FILE}: unreadable ({err})") from None
    if not isinstance(spec, dict) or spec.get("kind") != "seeds":
        raise RunDirError(f"{path}/{SEEDS_FILE}: not a seeds file")
    seeds = spec.get("seeds")
    if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds) or not seeds:
        raise RunDirError(f"{path}/{SEEDS_FILE}: 'seeds' must be a list of integers")
    if not isinstance(spec.get("config"), dict):
        raise RunDirError(f"{path}/{SEEDS_FILE}: 'config' must be an object")
    return spec


def seed_runs(path: Path) -> list[tuple[int, Path, dict]]:
    """(seed, its run directory, its config) for every seed, in order."""
    spec = read_seeds(path)
    return [
        (seed, Path(path) / f"seed-{k}", spec["config"] | {"seed": seed})
        for k, seed in enumerate(spec["seeds"])
    ]


# -- aggregation ----------------------------------------------------------------------
def rates_of(result: dict) -> dict[str, float]:
    """Every rate an eval.json holds, by a flat name (``goal``, ``step/1. ...``,
    ``achievement/collect_wood``)."""
    out = {}
    if "goal_success" in result:
        out["goal"] = result["goal_success"]["rate"]
    for name, rate in result.get("step_success", {}).items():
        out[f"step/{name}"] = rate["rate"]
    for name, rate in result.get("achievements", {}).items():
        out[f"achievement/{name}"] = rate["rate"]
    return out


def iqm_with_ci(values: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """rliable's IQM over seeds, with its stratified-bootstrap 95% interval."""
    from rliable import library as rly
    from rliable import metrics

    scores = {"x": np.asarray(values, float).reshape(-1, 1)}
    aggregate = lambda s: np.array([metrics.aggregate_iqm(s)])  # noqa: E731
    np.random.seed(seed)  # rliable's bootstrap draws from numpy's global state
    point, interval = rly.get_interval_estimates(scores, aggregate, reps=reps)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def aggregate(results: list[dict], seeds: list[int], reps: int = 2000) -> dict[str, Any]:
    """Mean ± SE and IQM [95% CI] across seeds of every rate the seeds all report."""
    if not results:
        raise ValueError("no seed to aggregate")
    per_seed = [rates_of(r) for r in results]
    names = [n for n in per_seed[0] if all(n in p for p in per_seed)]
    out: dict[str, Any] = {}
    for name in names:
        x = np.array([p[name] for p in per_seed], float)
        se = float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else 0.0
        iqm, lo, hi = iqm_with_ci(x, reps)
        out[name] = {
            "mean": float(x.mean()),
            "se": se,
            "iqm": iqm,
            "iqm_ci": [lo, hi],
            "per_seed": x.tolist(),
        }
    first = results[0]
    return {
        "kind": "seeds",
        "policy": first.get("policy"),
        "env": first.get("env"),
        "recipes": first.get("recipes"),
        "goal": first.get("goal"),
        "seeds": seeds,
        "episodes_per_seed": first.get("episodes"),
        "rates": out,
    }
