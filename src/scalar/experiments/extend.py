"""Raising a finished run's frame budget (``scalar resume RUN --total-frames N``): what
every algorithm shares. config.json takes the new total (so that a plain ``scalar
resume`` of an interrupted extension continues it) and lists each raise under
``extensions``: from which total, to which, at how many frames.

How the frames are spent is the algorithm's: a baseline's schedules (the learning rate,
PQN's epsilon) follow the new total as if the run had been configured for it, from the
update it reached; SCALAR's goal trains on over a fresh budget of what the new total
leaves (``scalar.algos.scalar.extend``).
"""

from __future__ import annotations

from pathlib import Path

from scalar.experiments.rundir import RunDir, write_json_atomic


def budget_refusal(run: RunDir, current: int | None, total: int) -> str | None:
    """Why ``run``, configured for ``current`` frames (None: SCALAR's per-skill budgets),
    cannot be raised to ``total`` (None: it can, or it is unfinished at that total)."""
    status = run.status
    if status.get("state") != "finished":
        if total == current:
            return None  # a plain resume
        done = f"{current:,} frames" if current else "its budgets"
        return f"it is not finished; resume it to its end ({done}) first, then extend it"
    if total == current:
        return f"it has finished its {total:,} frames; give a larger --total-frames"
    spent = status.get("frames")
    if not isinstance(spent, int) or isinstance(spent, bool):
        return "its status.json records no frame count"
    if total <= spent:
        return f"--total-frames {total:,} is not above the {spent:,} frames it has spent"
    return None


def raise_budget(run: RunDir, field: str, total: int, rewritten: dict | None = None) -> dict:
    """config.json with ``field`` raised to ``total`` (written atomically), the raise
    noted under ``extensions``; unchanged when it is already ``total``. ``rewritten``:
    what the config's own fields become (a baseline's derived sizes follow its frames)."""
    config = run.config
    old = config.get(field)
    if total == old:
        return config
    raises = config.get("extensions")
    raises = list(raises) if isinstance(raises, list) else []
    raises.append({"from": old, "to": total, "at_frames": run.status.get("frames")})
    config = {**config, **(rewritten or {}), field: total, "extensions": raises}
    write_json_atomic(Path(run.path) / "config.json", config)
    return config
