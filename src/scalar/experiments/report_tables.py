"""The tables of ``scalar report``: status, trained-skill records, experiment cells,
seeds, and an evaluation's rates and episode endings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from scalar.experiments.report_html import pct, table
from scalar.experiments.report_io import Skip, esc, read_json


def status_rows(status: dict) -> list[list[Any]]:
    return [[k, v] for k, v in status.items() if not isinstance(v, dict | list)]


def records_html(run: Path) -> str:
    """Each trained skill's frames, share of them on target, training success,
    graduation, restarts, reward-only revisions and retrains, from the library (``scalar status`` prints it)."""
    records = read_json(run / "library" / "meta.json").get("records")
    if not isinstance(records, list):
        raise Skip("library/meta.json: no records")
    header = [
        "skill",
        "frames",
        "on target",
        "success",
        "graduated",
        "restarts",
        "reward revisions",
        "retrains",
    ]
    rows = []
    for r in records:
        if not isinstance(r, dict):
            continue
        share, rate = r.get("target_frame_fraction"), r.get("success_rate")
        rows.append(
            [
                f"{r.get('skill')}({r.get('n')})",
                f"{r['frames']:,}" if isinstance(r.get("frames"), int) else r.get("frames"),
                f"{share:.0%}" if isinstance(share, int | float) else share,
                f"{rate:.1%}" if isinstance(rate, int | float) else rate,
                "yes" if r.get("graduated") else "no",
                r.get("restarts", 0),
                r.get("reshapes", 0),
                r.get("retrains", 0),
            ]
        )
    return table(header, rows)


def cells_html(path: Path) -> str:
    cells = read_json(path / "results.json").get("cells", [])
    rows = []
    for cell in cells if isinstance(cells, list) else []:
        if isinstance(cell, dict):
            frames = cell.get("frames", {})
            mean = frames.get("mean") if isinstance(frames, dict) else frames
            rows.append(
                [
                    cell.get("key"),
                    cell.get("kind"),
                    cell.get("seeds"),
                    mean,
                    cell.get("wall_time_s"),
                    cell.get("compilations"),
                ]
            )
    return table(["cell", "kind", "seeds", "frames", "wall time (s)", "compilations"], rows)


def seed_status_html(path: Path) -> str:
    rows = []
    for run in sorted(path.glob("seed-*")):
        try:
            status = read_json(run / "status.json")
        except Skip as err:
            rows.append([run.name, str(err), "", "", ""])
            continue
        keys = ("state", "frames", "wall_time_s", "compilations")
        rows.append([run.name, *(status.get(k, "—") for k in keys)])
    return table(["seed", "state", "frames", "wall time (s)", "compilations"], rows)


def eval_html(result: dict) -> str:
    rows = []
    if isinstance(result.get("goal_success"), dict):
        goal = result["goal_success"]
        rows.append(
            [f"goal: {result.get('goal', '?')}", pct(goal.get("rate")), pct(goal.get("se"))]
        )
    for group in ("step_success", "achievements"):
        values = result.get(group)
        for name, rate in (values if isinstance(values, dict) else {}).items():
            if isinstance(rate, dict):
                rows.append([f"{group}: {name}", pct(rate.get("rate")), pct(rate.get("se"))])
    facts = [
        [k, result[k]]
        for k in ("policy", "episodes", "length_mean", "return_mean", "truncated")
        if k in result
    ]
    return (
        table(["", "value"], facts)
        + table(["rate", "success (%)", "SE (%)"], rows)
        + endings_html(result)
    )


def endings_html(result: dict) -> str:
    """How the episodes ended, and what the deaths left (absent before evaluations kept it)."""
    ends = result.get("ends")
    if not isinstance(ends, dict) or not ends:
        return ""
    total = sum(v for v in ends.values() if isinstance(v, int | float)) or 1
    rows = [[k, v, pct(v / total) if isinstance(v, int | float) else ""] for k, v in ends.items()]
    out = "<h4>How the episodes ended</h4>" + table(["ending", "episodes", "share (%)"], rows)
    deaths = result.get("deaths")
    if isinstance(deaths, dict) and deaths.get("count"):
        needs = deaths.get("needs") if isinstance(deaths.get("needs"), dict) else {}
        facts = [
            ["deaths", deaths.get("count")],
            ["asleep in the step that killed them (%)", pct(deaths.get("asleep"))],
            ["mean length (steps)", deaths.get("length_mean")],
            *([f"mean {k} left", v] for k, v in needs.items()),
        ]
        out += table(["at death", ""], facts)
    return out


def seeds_rates_html(result: dict) -> str:
    rows = []
    for name, r in (result.get("rates") or {}).items():
        if isinstance(r, dict):
            ci = r.get("iqm_ci") or ["?", "?"]
            per_seed = ", ".join(pct(v) for v in r.get("per_seed", []))
            ci_text = f"[{pct(ci[0])}, {pct(ci[1])}]" if len(ci) == 2 else "—"
            rows.append(
                [name, pct(r.get("mean")), pct(r.get("se")), pct(r.get("iqm")), ci_text, per_seed]
            )
    head = f"{len(result.get('seeds', []))} seeds, {result.get('episodes_per_seed', '?')} episodes each; in %."
    return f"<p>{esc(head)}</p>" + table(
        ["rate", "mean", "SE", "IQM", "IQM 95% CI", "per seed"], rows
    )
