"""The curves of ``scalar report``: fresh-world evaluations and training, as PNGs."""

from __future__ import annotations

import io
from pathlib import Path

from scalar.experiments.figures import headless_pyplot as _plt
from scalar.experiments.report_html import img, note
from scalar.experiments.report_io import Skip, read_jsonl

MAX_SERIES = 8
"""Evaluation series drawn at most (a baseline's achievements, the most reached)."""


def figure_png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    _plt().close(fig)
    return buffer.getvalue()


def eval_points(records: list[dict]) -> dict[str, list[tuple[float, float, float]]]:
    """(frames, rate, se) per series of evals.jsonl: the goal for SCALAR, else every
    achievement that was ever reached."""
    series: dict[str, list[tuple[float, float, float]]] = {}
    for r in records:
        frames = r.get("frames")
        if not isinstance(frames, int | float):
            continue
        rates = {"goal": r["goal_success"]} if isinstance(r.get("goal_success"), dict) else {}
        if not rates and isinstance(r.get("achievements"), dict):
            rates = r["achievements"]
        for name, rate in rates.items():
            if isinstance(rate, dict) and isinstance(rate.get("rate"), int | float):
                series.setdefault(name, []).append((frames, rate["rate"], rate.get("se") or 0.0))
    reached = {k: v for k, v in series.items() if max(p[1] for p in v) > 0 or k == "goal"}
    best = sorted(reached, key=lambda k: -max(p[1] for p in reached[k]))[:MAX_SERIES]
    return {k: reached[k] for k in best}


def training_points(records: list[dict]) -> tuple[str, dict[str, list[tuple[float, float]]]]:
    """(what, points per series) of metrics.jsonl: success per skill in training
    (SCALAR) or the mean episode return (baselines)."""
    key = "success_rate" if any("success_rate" in r for r in records) else "return_mean"
    series: dict[str, list[tuple[float, float]]] = {}
    for r in records:
        if isinstance(r.get("frames"), int | float) and isinstance(r.get(key), int | float):
            series.setdefault(str(r.get("skill", key)), []).append((r["frames"], r[key]))
    return key, series


def draw_curves(ax, panel: str, label: str, records: list[dict]) -> tuple[int, str]:
    """Draw one run's series of ``panel`` (eval or train); (series drawn, y label)."""
    if panel == "eval":
        series = eval_points(records)
        for name, pts in series.items():
            x, y, se = zip(*pts)
            pct_y, pct_se = [100 * v for v in y], [100 * s for s in se]
            ax.errorbar(x, pct_y, pct_se, label=f"{label} {name}".strip(), capsize=2)
        return len(series), "success (%)"
    key, by_skill = training_points(records)
    scale = 100 if key == "success_rate" else 1
    for name, pts in by_skill.items():
        x, y = zip(*pts)
        ax.plot(x, [scale * v for v in y], ".-", ms=3, label=f"{label} {name}".strip())
    return len(by_skill), "training success (%)" if scale == 100 else "episode return"


def curve_pngs(runs: list[tuple[str, Path]]) -> list[str]:
    """Two figures over the (label, run) pairs: fresh-world evaluations (evals.jsonl) and
    training (metrics.jsonl); a run without the file gets a note instead."""
    plt, parts = _plt(), []
    for name, panel, title in (
        ("evals.jsonl", "eval", "fresh-world evaluations (evals.jsonl)"),
        ("metrics.jsonl", "train", "training (metrics.jsonl)"),
    ):
        fig, ax = plt.subplots(figsize=(7, 3.2))
        drawn, ylabel = 0, ""
        for label, run in runs:
            try:
                records = read_jsonl(run / name)
            except Skip as err:
                parts.append(note(f"{label}: {err}" if label else str(err)))
                continue
            count, ylabel = draw_curves(ax, panel, label, records)
            drawn += count
        if drawn:
            ax.set(xlabel="frames", ylabel=ylabel, title=title)
            ax.legend(fontsize=7, ncol=2)
            parts.append(img(figure_png(fig), "image/png", title))
        else:
            plt.close(fig)
    return parts
