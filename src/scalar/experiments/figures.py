"""An experiment's figures (matplotlib, PNG and SVG) from its results.json.

- ``success``: every cell's headline rate, mean ± SE, grouped by row;
- ``curves``: training curves from ``evals.jsonl``, mean ± SE over seeds (Figure 2);
- ``frames_on_target``: the share of frames spent on the skill in training (Figure 4);
- ``resources``: what the goal's plan gathers with the KB's prior and after analysis
  (Figure 3);
- ``table``: the results table as a figure (Table 1).
"""

from __future__ import annotations

import math
from pathlib import Path


def headless_pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, exp_dir: Path, name: str) -> list[str]:
    folder = exp_dir / "figures"
    folder.mkdir(exist_ok=True)
    paths = []
    for ext in ("png", "svg"):
        path = folder / f"{name}.{ext}"
        fig.savefig(path, dpi=120, bbox_inches="tight")
        paths.append(str(path.relative_to(exp_dir)))
    headless_pyplot().close(fig)
    return paths


def success_bars(results: dict, exp_dir: Path) -> list[str]:
    plt = headless_pyplot()
    bars = [
        (f"{c['labels']['row']}\n{col}", v["mean"], v["se"])
        for c in results["cells"]
        for col, v in c["values"].items()
    ]
    if not bars:
        return []
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(bars)), 3.2))
    ax.bar(range(len(bars)), [100 * b[1] for b in bars], yerr=[100 * b[2] for b in bars], capsize=3)
    ax.set_xticks(range(len(bars)), [b[0] for b in bars], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.set_title(results["title"], fontsize=9)
    return _save(fig, exp_dir, "success")


def _mean_curve(curves: list[list[tuple[int, float]]]):
    """Mean frames and mean ± SE value per point index, over the seeds that have it."""
    points = []
    for i in range(max((len(c) for c in curves), default=0)):
        have = [c[i] for c in curves if len(c) > i]
        frames = sum(p[0] for p in have) / len(have)
        values = [p[1] for p in have]
        mean = sum(values) / len(values)
        n = len(values)
        se = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n) if n > 1 else 0.0
        points.append((frames, mean, se))
    return points


def training_curves(results: dict, exp_dir: Path) -> list[str]:
    plt = headless_pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    drawn = 0
    for cell in results["cells"]:
        for column, curves in cell.get("curves", {}).items():
            points = _mean_curve(curves)
            if len(points) < 2:
                continue
            x = [p[0] for p in points]
            y = [100 * p[1] for p in points]
            se = [100 * p[2] for p in points]
            label = f"{cell['labels']['row']} ({column})"
            ax.plot(x, y, label=label)
            ax.fill_between(
                x, [a - b for a, b in zip(y, se)], [a + b for a, b in zip(y, se)], alpha=0.2
            )
            drawn += 1
    if not drawn:
        plt.close(fig)
        return []
    ax.set_xlabel("frames")
    ax.set_ylabel("success on fresh worlds (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=6)
    ax.set_title(f"{results['title']} (mean ± SE over seeds)", fontsize=9)
    return _save(fig, exp_dir, "curves")


def frames_on_target_bars(results: dict, exp_dir: Path) -> list[str]:
    cells = [c for c in results["cells"] if c.get("frames_on_target")]
    if not cells:
        return []
    plt = headless_pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(7.5, 3.0))
    names = [c["labels"]["row"] for c in cells]
    on = [c["frames_on_target"] for c in cells]
    a.bar(names, [100 * v["mean"] for v in on], yerr=[100 * v["se"] for v in on], capsize=3)
    a.set_ylabel("frames on the target skill (%)")
    goal = [next(iter(c["values"].values()), {"mean": 0.0, "se": 0.0}) for c in cells]
    b.bar(names, [100 * v["mean"] for v in goal], yerr=[100 * v["se"] for v in goal], capsize=3)
    b.set_ylabel("goal success (%)")
    for ax in (a, b):
        ax.tick_params(axis="x", labelsize=7, rotation=20)
    return _save(fig, exp_dir, "frames_on_target")


def resource_bars(results: dict, exp_dir: Path) -> list[str]:
    cell = next((c for c in results["cells"] if c.get("resources")), None)
    if cell is None:
        return []
    plt = headless_pyplot()
    prior, after = cell["resources"]["prior"], cell["resources"]["after"]
    items = sorted(set(prior) | set(after))
    fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(items)), 3.0))
    xs = range(len(items))
    ax.bar([x - 0.2 for x in xs], [prior.get(k, 0) for k in items], width=0.4, label="KB prior")
    ax.bar(
        [x + 0.2 for x in xs], [after.get(k, 0) for k in items], width=0.4, label="after analysis"
    )
    ax.set_xticks(list(xs), items)
    ax.set_ylabel("gathered before the goal")
    ax.legend(fontsize=7)
    return _save(fig, exp_dir, "resources")


def table_figure(results: dict, exp_dir: Path) -> list[str]:
    from scalar.experiments.tables import table

    header, rows = table(results)
    if not rows:
        return []
    plt = headless_pyplot()
    fig, ax = plt.subplots(figsize=(1.6 * len(header), 0.35 * (len(rows) + 2)))
    ax.axis("off")
    ax.table(cellText=rows, colLabels=header, loc="center").auto_set_font_size(True)
    return _save(fig, exp_dir, "table")


def write_figures(results: dict, exp_dir: Path) -> list[str]:
    paths = success_bars(results, exp_dir) + training_curves(results, exp_dir)
    paths += frames_on_target_bars(results, exp_dir) if results["experiment"] == "reset" else []
    paths += resource_bars(results, exp_dir) if results["experiment"] == "analysis" else []
    paths += table_figure(results, exp_dir) if results["experiment"] == "main" else []
    results["figures"] = paths
    return paths
