"""``scalar status RUN_DIR``: where a run stands, live or not, without touching it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from scalar.cli.common import fail
from scalar.symbolic.endings import ends_text


def status_cmd(
    run_dir: Path = typer.Argument(
        ..., help="A run directory (SCALAR or a baseline), a seeds or an experiment directory."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the status as JSON."),
) -> None:
    """Where a run stands: whether a process owns it now, frames against its budget,
    each trained skill's frames, share on target, success and restarts, the latest
    curve point and the goal plan before and after analysis; for a seeds or an
    experiment directory, every run's state, frames and owner. Never takes a run's
    lock: safe on a live run."""
    from scalar.experiments.run_status import collection_status, run_status
    from scalar.experiments.rundir import RunDirError

    out = Console(width=None if sys.stdout.isatty() else 160)
    try:
        status = collection_status(run_dir) or run_status(run_dir)
    except RunDirError as err:
        fail(str(err))
    if as_json:
        print(json.dumps(status, indent=2))
    elif "runs" in status:
        print_collection(status, out)
    else:
        print_status(status, out)


def print_collection(s: dict, console: Console) -> None:
    """An experiment's or a seeds directory's runs, one row each, and the counts."""
    table = Table(title=f"{s['kind']} {s['name']}")
    for column in ("run", "state", "frames", "owned by"):
        table.add_column(column, justify="right" if column == "frames" else "left")
    for r in s["runs"]:
        holder = r.get("holder")
        owner = "-" if holder is None else (f"pid {holder}" if holder > 0 else "a process")
        state = r["state"]
        if state == "running" and holder is None:
            state = "running, unowned (killed?)"
        table.add_row(r["run"], str(state), _frames(r["frames"]), owner)
    console.print(table)
    counts: dict[str, int] = {}
    for r in s["runs"]:
        counts[str(r["state"])] = counts.get(str(r["state"]), 0) + 1
    console.print(", ".join(f"{n} {state}" for state, n in sorted(counts.items())), highlight=False)


def _state_line(s: dict) -> str:
    state, holder = s["state"], s["holder"]
    if holder is not None:
        owner = f"pid {holder}" if holder > 0 else "another process"
        return f"{state}, owned by {owner} now"
    if state == "running":
        return (
            f"running by its status, but no process owns it (killed or crashed): "
            f"`scalar resume {s['run']}` continues it"
        )
    return f"{state}" + (f" ({s['error']})" if s.get("error") else "")


def _frames(value) -> str:
    return "?" if value is None else f"{value:,.0f}"


def print_status(s: dict, console: Console) -> None:
    what = f"{s['algo']} on {s['env']}" + (f", goal {s['goal']}" if s.get("goal") else "")
    console.print(f"[bold]{s['run']}[/]: {what}", soft_wrap=True, highlight=False)
    console.print(f"state: {_state_line(s)}", soft_wrap=True, highlight=False)
    frames = f"frames: {_frames(s['frames'])}"
    if s.get("budget"):
        frames += f" of {_frames(s['budget'])} ({s['frames'] / s['budget']:.1%})"
    for raised in s.get("extensions", []):
        was = "its budgets" if raised["from"] is None else _frames(raised["from"])
        frames += f" (extended from {was} at {_frames(raised['at_frames'])})"
    if s.get("frames_per_skill"):
        frames += f"; {_frames(s['frames_per_skill'])} per skill"
    if s.get("wall_time_s") is not None:
        frames += f"; wall {s['wall_time_s'] / 60:.1f} min (at the last save)"
    if s.get("compilations") is not None:
        frames += f"; compilations {s['compilations']}"
    console.print(frames, highlight=False)
    if s.get("checkpoint_frames") is not None:
        console.print(
            f"mid-skill checkpoint at {_frames(s['checkpoint_frames'])} frames: "
            "a resume goes on from there",
            highlight=False,
        )
    now = s.get("now")
    if now and "skill" in now:
        console.print(
            f"latest update: {now['skill']}, {_frames(now.get('skill_frames'))}/"
            f"{_frames(now.get('skill_budget'))} skill frames, training success "
            f"{now.get('success_rate', 0):.1%}, on target {now.get('target_frame_fraction', 0):.0%}"
            f", {now.get('sps', 0):,.0f} SPS",
            highlight=False,
        )
    elif now:
        console.print(
            f"latest update: {now.get('update', '?')}, {now.get('sps', 0):,.0f} SPS",
            highlight=False,
        )
    if s.get("skills"):
        table = Table(title="trained skills (library)")
        for column in ("skill", "frames", "on target", "success", "graduated", "restarts"):
            table.add_column(column, justify="left" if column == "skill" else "right")
        for r in s["skills"]:
            retrained = f", +{r['retrains']} retrain" if r.get("retrains") else ""
            table.add_row(
                f"{r['skill']}({r['n']})",
                _frames(r.get("frames")),
                f"{r.get('target_frame_fraction') or 0:.0%}",
                f"{r.get('success_rate') or 0:.1%}",
                ("yes" if r.get("graduated") else "no") + retrained,
                str(r.get("restarts") or 0)
                + (f" (+{r['reshapes']} reward)" if r.get("reshapes") else ""),
            )
        console.print(table)
        rest = (s["frames"] or 0) - sum(r.get("frames") or 0 for r in s["skills"])
        if rest > 0:
            console.print(
                f"frames outside these records: {_frames(rest)} (the skill in training, "
                "attempts that a revision restarted)",
                highlight=False,
            )
    ev = s.get("last_eval")
    if ev:
        line = f"last curve point at {_frames(ev.get('frames'))} frames"
        goal = ev.get("goal_success")
        if isinstance(goal, dict) and "rate" in goal:
            line += f": goal success {goal['rate']:.1%} ± {goal.get('se', 0):.1%}"
        elif isinstance(ev.get("headline"), int | float):
            line += f": Crafter score {ev['headline']:.1f}%"
        steps = ev.get("step_success")
        if isinstance(steps, dict):
            rates = [f"{k} {v['rate']:.0%}" for k, v in steps.items() if isinstance(v, dict)]
            line += "; steps " + ", ".join(rates)
        elif isinstance(ev.get("achievements"), dict):
            rates = {k: v["rate"] for k, v in ev["achievements"].items() if isinstance(v, dict)}
            top = sorted(rates.items(), key=lambda kv: -kv[1])[:5]
            line += "; " + ", ".join(f"{k} {v:.0%}" for k, v in top)
        console.print(line, soft_wrap=True, highlight=False)
        ends = ends_text(ev)
        if ends:
            console.print(ends, soft_wrap=True, highlight=False)
    plans = s.get("plans")
    if plans:
        for label, key in (("goal plan with the starting KB", "start"), ("as trained", "trained")):
            console.print(f"{label}: " + " -> ".join(plans[key]), soft_wrap=True, highlight=False)
    for note in s.get("notes", []):
        console.print(f"[yellow]left out:[/] {note}", soft_wrap=True, highlight=False)


def register(app: typer.Typer) -> None:
    app.command("status")(status_cmd)
