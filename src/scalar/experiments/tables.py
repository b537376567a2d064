"""An experiment's results.json, and its table as Markdown and CSV.

Every cell gives its rates as mean ± SE: across seeds for a seeds directory, else the
binomial SE of its own evaluation episodes. A SCALAR cell's value is its goal success;
a baseline's is its rate of the goal achievement (every baseline trains on all
achievements, so one baseline run fills every goal column of Table 1).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from scalar.experiments.paper import Experiment
from scalar.experiments.runner import run_dirs
from scalar.experiments.seeds import is_seeds_dir, rates_of


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def cell_rates(path: Path) -> dict[str, dict]:
    """name -> {mean, se, per_seed} of every rate the cell's eval.json holds."""
    result = _read(path / "eval.json")
    if not isinstance(result, dict):
        return {}
    if result.get("kind") == "seeds":
        return {
            name: {"mean": r["mean"], "se": r["se"], "per_seed": r.get("per_seed", [])}
            for name, r in result.get("rates", {}).items()
        }
    out = {}
    for name, rate in rates_of(result).items():
        se = _episode_se(result, name)
        out[name] = {"mean": rate, "se": se, "per_seed": [rate]}
    return out


def _episode_se(result: dict, name: str) -> float:
    head, _, rest = name.partition("/")
    source = {"goal": result.get("goal_success")}
    if head == "step":
        source = result.get("step_success", {}).get(rest)
    elif head == "achievement":
        source = result.get("achievements", {}).get(rest)
    else:
        source = source["goal"]
    return float(source.get("se", 0.0)) if isinstance(source, dict) else 0.0


def _mean_se(values: list[float]) -> dict:
    n = len(values)
    mean = sum(values) / n if n else float("nan")
    se = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n) if n > 1 else 0.0
    return {"mean": mean, "se": se, "per_seed": values}


def frames_on_target(run: Path) -> float | None:
    """A SCALAR run's share of frames spent on the skill in training (Figure 4)."""
    meta = _read(run / "library" / "meta.json")
    records = meta.get("records") if isinstance(meta, dict) else None
    if not records:
        return None
    frames = sum(r["frames"] for r in records)
    on = sum(r["frames"] * r["target_frame_fraction"] for r in records)
    return on / frames if frames else None


def resources(run: Path) -> dict | None:
    """Figure 3: what the goal's plan gathers with the KB's prior and after analysis."""
    from scalar.algos.scalar.run_config import TrainRunConfig, load_run_kb
    from scalar.planner import plan
    from scalar.skills import parse_kb

    config, meta = _read(run / "config.json"), _read(run / "library" / "meta.json")
    if not isinstance(config, dict) or not isinstance(meta, dict) or "kb" not in meta:
        return None
    try:
        cfg = TrainRunConfig.from_dict(config)
        merge = cfg.ephemeral_substitution
        prior = plan(load_run_kb(cfg), cfg.goal, merge_ephemeral=merge).gathered
        after = plan(parse_kb(meta["kb"]), cfg.goal, merge_ephemeral=merge).gathered
    except Exception:  # noqa: BLE001 - a run whose KB no longer plans has no bars
        return None
    return {"prior": dict(prior), "after": dict(after)}


def curve(run: Path, value: str) -> list[tuple[int, float]]:
    out = []
    for line in (
        (run / "evals.jsonl").read_text().splitlines() if (run / "evals.jsonl").exists() else []
    ):
        try:
            record = json.loads(line)
            rate = rates_of(record).get(value)
        except (ValueError, AttributeError):
            continue
        if rate is not None:
            out.append((int(record["frames"]), float(rate)))
    return out


def headline_name(cell: dict, column: str) -> str:
    """Which rate fills ``column`` for this cell."""
    if cell["kind"] == "baseline":
        return f"achievement/{cell['labels'].get('achievement', column)}"
    return "goal"


def collect(exp: Experiment, spec: dict, exp_dir: Path) -> dict:
    cells = []
    for cell in spec["cells"]:
        path = exp_dir / "runs" / cell["key"]
        runs = run_dirs(path) if path.exists() else []
        entry = {
            "key": cell["key"],
            "labels": cell["labels"],
            "kind": cell["kind"],
            "dir": str(path.relative_to(exp_dir)),
            "seeds": len(runs),
            "seeds_dir": path.exists() and is_seeds_dir(path),
            "rates": cell_rates(path),
        }
        statuses = [_read(r / "status.json") or {} for r in runs]
        entry["frames"] = _mean_se([float(s.get("frames", 0)) for s in statuses])
        entry["wall_time_s"] = sum(float(s.get("wall_time_s") or 0.0) for s in statuses)
        entry["compilations"] = [s.get("compilations") for s in statuses]
        if cell["kind"] == "scalar":
            fractions = [f for f in (frames_on_target(r) for r in runs) if f is not None]
            if fractions:
                entry["frames_on_target"] = _mean_se(fractions)
            if exp.name == "analysis" and runs:
                entry["resources"] = resources(runs[0])
        columns = cell["labels"]["column"].split(",")
        entry["values"] = {}
        entry["curves"] = {}
        for column in columns:
            name = headline_name(cell, column)
            if name in entry["rates"]:
                entry["values"][column] = entry["rates"][name]
            entry["curves"][column] = [curve(r, name) for r in runs]
        cells.append(entry)
    return {k: v for k, v in spec.items() if k != "cells"} | {"cells": cells}


def table(results: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per row label, one column per column label."""
    rows: dict[str, dict[str, str]] = {}
    columns: list[str] = []
    for cell in results["cells"]:
        row = rows.setdefault(cell["labels"]["row"], {})
        for column, value in cell["values"].items():
            if column not in columns:
                columns.append(column)
            row[column] = f"{100 * value['mean']:.1f} ± {100 * value['se']:.1f}"
        for column in cell["labels"]["column"].split(","):
            if column not in columns:
                columns.append(column)
            row.setdefault(column, "—")
    first = "" if results["experiment"] != "main" else "method"
    header = [first or "setting", *columns]
    return header, [[name, *(r.get(c, "—") for c in columns)] for name, r in rows.items()]


def write_tables(results: dict, exp_dir: Path) -> None:
    header, rows = table(results)
    lines = [
        f"# {results['title']}",
        "",
        f"{results['env']}, scale {results['scale']}, {results['seeds']} seed(s); "
        "success in %, mean ± SE.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
    ]
    extra = _extra_rows(results)
    if extra:
        lines += ["", *extra]
    (exp_dir / "table.md").write_text("\n".join(lines) + "\n")
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["key", "row", "column", "rate", "mean", "se", "seeds", "frames"])
    for cell in results["cells"]:
        for column, value in cell["values"].items():
            writer.writerow(
                [
                    cell["key"],
                    cell["labels"]["row"],
                    column,
                    headline_name(cell, column),
                    value["mean"],
                    value["se"],
                    cell["seeds"],
                    cell["frames"]["mean"],
                ]
            )
    (exp_dir / "table.csv").write_text(buffer.getvalue())


def _extra_rows(results: dict) -> list[str]:
    """Frames on target (reset), resources (analysis), frames for everything."""
    lines = ["| cell | frames (mean) | frames on target | wall time (s) | compilations |"]
    lines.append("|---|---|---|---|---|")
    for cell in results["cells"]:
        target = cell.get("frames_on_target")
        on = f"{100 * target['mean']:.1f}% ± {100 * target['se']:.1f}" if target else "—"
        comp = ",".join(str(c) for c in cell["compilations"])
        lines.append(
            f"| {cell['key']} | {cell['frames']['mean']:,.0f} | {on} | "
            f"{cell['wall_time_s']:.0f} | {comp} |"
        )
    for cell in results["cells"]:
        if cell.get("resources"):
            prior, after = cell["resources"]["prior"], cell["resources"]["after"]
            items = sorted(set(prior) | set(after))
            lines += ["", f"Resources gathered before the goal ({cell['key']}):", ""]
            lines += ["| item | KB prior | after analysis |", "|---|---|---|"]
            lines += [f"| {k} | {prior.get(k, 0)} | {after.get(k, 0)} |" for k in items]
    return lines
