"""What a run directory says about itself, for ``scalar status``: whether a process owns
it now, how far it is, what each trained skill cost and the latest curve point.

Read-only: it never takes the run's lock (a live run is left alone, and a ``resume``
started at the same moment is never refused because of it). A damaged file is named in
``notes`` and its part left out; nothing here raises for a file's content.
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import Any

from scalar.experiments.report_io import Skip, read_json
from scalar.experiments.rundir import LOCK_NAME, RunDir, RunDirError

RECORD_FIELDS = (
    "skill",
    "n",
    "frames",
    "wall_time_s",
    "success_rate",
    "graduated",
    "target_frame_fraction",
    "restarts",
    "retrains",
    "reshapes",
)
"""What ``status`` shows of each trained skill's record in the library."""


def lock_holder(run_path: Path) -> int | None:
    """The pid of the process that holds the run's lock now, None if none does.

    Linux lists every flock in ``/proc/locks`` (pid, device and inode), which answers
    without touching the lock; elsewhere a shared non-blocking probe, released at once.
    """
    lock = Path(run_path) / LOCK_NAME
    try:
        st = os.stat(lock)
    except OSError:
        return None
    try:
        table = Path("/proc/locks").read_text()
    except OSError:
        return _probe(lock)
    for line in table.splitlines():
        # "1: FLOCK  ADVISORY  WRITE 1234 fe:00:5473736 0 EOF"; a waiter's line has "->"
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK" or "->" in fields:
            continue
        dev = fields[5].split(":")
        try:
            major, minor, inode = int(dev[0], 16), int(dev[1], 16), int(dev[2])
            pid = int(fields[4])
        except (ValueError, IndexError):
            continue
        if inode == st.st_ino and os.makedev(major, minor) == st.st_dev:
            return pid
    return None


def _probe(lock: Path) -> int | None:
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        owner = os.read(fd, 32).decode(errors="replace").strip()
        return int(owner) if owner.isdigit() else -1
    finally:
        os.close(fd)
    return None


def run_status(run_path: Path) -> dict[str, Any]:
    """The run's state as one JSON-able dict. RunDirError only when ``run_path`` is not
    a run directory at all (config.json or status.json missing or unreadable)."""
    run = RunDir.open(run_path)
    config, status = run.config, run.status
    notes: list[str] = []
    env = config.get("env")
    out: dict[str, Any] = {
        "run": str(run_path),
        "algo": config.get("algo"),
        "env": env.get("name") if isinstance(env, dict) else None,
        "goal": config.get("goal"),
        "state": status.get("state"),
        "error": status.get("error"),
        "holder": lock_holder(run.path),
        "frames": _number(status.get("frames")),
        "budget": _number(config.get("total_frames") if "goal" in config else config.get("frames")),
        "frames_per_skill": _number(config.get("frames_per_skill")),
        "extensions": _extensions(config.get("extensions")),
        "wall_time_s": _number(status.get("wall_time_s")),
        "compilations": status.get("compilations"),
        "checkpoint_frames": None,
        "notes": notes,
    }
    last = _last(run.path / "metrics.jsonl", notes)
    if last is not None:
        out["frames"] = max(out["frames"] or 0, _number(last.get("frames")) or 0)
        keys = ("skill", "plan", "skill_frames", "skill_budget", "success_rate")
        now = {k: last[k] for k in (*keys, "target_frame_fraction", "sps", "update") if k in last}
        out["now"] = now
    out["skills"] = _records(run.path / "library" / "meta.json", notes)
    out["checkpoint_frames"] = _checkpoint(
        run.path / "progress" / "meta.json", out["skills"], notes
    )
    out["last_eval"] = _last(run.path / "evals.jsonl", notes)
    if out["skills"] is not None:
        from scalar.algos.scalar.spec_history import goal_plans

        plans = goal_plans(run.path)
        out["plans"] = None if plans is None else {"start": plans[0], "trained": plans[1]}
    return out


def _checkpoint(path: Path, records: list[dict] | None, notes: list[str]) -> int | None:
    """Where a resume would start: the frames of the mid-skill checkpoint on disk, read
    from the file itself (status.json is written after it, so a kill between the two
    leaves status.json a checkpoint behind). None when there is none, or when it was
    written against an older library (a resume ignores it)."""
    if not path.exists():
        return None
    try:
        if not path.is_file():
            raise Skip(f"{path.name}: not a regular file")
        meta = read_json(path)
        start, frames, written = (
            meta.get(k) for k in ("attempt_start_frames", "frames", "records")
        )
        if not all(
            isinstance(v, int) and not isinstance(v, bool) for v in (start, frames, written)
        ):
            raise Skip(f"{path.name}: frames or records is not an integer")
    except Skip as why:
        notes.append(f"progress/{why}")
        return None
    return start + frames if written == len(records or []) else None


def _extensions(raises: Any) -> list[dict]:
    """The totals ``scalar resume --total-frames`` raised (from, to, at which frames);
    entries that are not of that shape are left out."""
    if not isinstance(raises, list):
        return []
    keys = ("from", "to", "at_frames")
    return [
        {k: _number(r.get(k)) for k in keys}
        for r in raises
        if isinstance(r, dict) and _number(r.get("to")) is not None
    ]


def _number(value: Any) -> float | None:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    return value if ok else None


TAIL_BYTES = 1 << 20
"""How much of the end of a .jsonl file ``status`` reads for its last record: enough for
any record, and a paper-sized run's tens of MB of metrics are never read whole."""


def _last(path: Path, notes: list[str]) -> dict | None:
    """The last whole, readable JSON object of a .jsonl file (a line being written or
    damaged is passed over), None when there is none."""
    if not path.exists():
        return None
    if not path.is_file():
        notes.append(f"{path.name}: not a regular file")
        return None
    try:
        with open(path, "rb") as fh:
            size = fh.seek(0, os.SEEK_END)
            fh.seek(max(0, size - TAIL_BYTES))
            lines = fh.read(TAIL_BYTES).split(b"\n")
    except OSError as err:
        notes.append(f"{path.name}: unreadable ({err.strerror or type(err).__name__})")
        return None
    for line in reversed(lines[1:] if size > TAIL_BYTES else lines):
        try:
            record = json.loads(line)
        except (ValueError, RecursionError):
            continue
        if isinstance(record, dict):
            return record
    return None


def _records(path: Path, notes: list[str]) -> list[dict] | None:
    """The library's skill records (SCALAR runs), None when there is no library."""
    if not path.exists():
        return None
    if not path.is_file():
        notes.append(f"library/{path.name}: not a regular file")
        return None
    try:
        meta = read_json(path)
        records = meta.get("records", [])
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise Skip(f"{path.name}: 'records' is not a list of objects")
    except Skip as why:
        notes.append(f"library/{why}")
        return None
    return [{k: r.get(k) for k in RECORD_FIELDS} for r in records]


def collection_status(path: Path) -> dict[str, Any] | None:
    """One row per run of an experiment directory (its cells, their seeds) or of a
    seeds directory; None when ``path`` is neither. RunDirError when its
    experiment.json or seeds.json is unreadable."""
    from scalar.experiments.seeds import is_seeds_dir, read_seeds

    path = Path(path)
    if (path / "experiment.json").is_file():
        try:
            spec = read_json(path / "experiment.json")
        except Skip as why:
            raise RunDirError(f"{path}/{why}") from None
        cells = spec.get("cells")
        if not isinstance(cells, list):
            raise RunDirError(f"{path}/experiment.json: 'cells' is not a list")
        rows = []
        for cell in cells:
            key = cell.get("key") if isinstance(cell, dict) else None
            if not isinstance(key, str) or not _relative(key):
                continue
            for label, run in _runs_of(path / "runs" / key, key):
                rows.append(_row(label, run))
        return {"kind": "experiment", "name": spec.get("experiment"), "runs": rows}
    if is_seeds_dir(path):
        seeds = read_seeds(path)["seeds"]
        rows = [_row(f"seed-{k} (seed {s})", path / f"seed-{k}") for k, s in enumerate(seeds)]
        return {"kind": "seeds", "name": str(path), "runs": rows}
    return None


def _relative(key: str) -> bool:
    parts = Path(key).parts
    return bool(parts) and not Path(key).is_absolute() and ".." not in parts


def _runs_of(cell: Path, key: str) -> list[tuple[str, Path]]:
    from scalar.experiments.seeds import is_seeds_dir, read_seeds

    if is_seeds_dir(cell):
        try:
            count = len(read_seeds(cell)["seeds"])
        except RunDirError:
            return [(key, cell)]
        return [(f"{key}/seed-{k}", cell / f"seed-{k}") for k in range(count)]
    return [(key, cell)]


def _row(label: str, run: Path) -> dict[str, Any]:
    row: dict[str, Any] = {"run": label, "state": "absent", "frames": None, "holder": None}
    if not run.is_dir() or not any(run.iterdir()):
        return row
    row["holder"] = lock_holder(run)
    try:
        status = RunDir.open(run).status
    except RunDirError as err:
        return row | {"state": "unreadable", "error": str(err)}
    row["state"], row["frames"] = status.get("state"), _number(status.get("frames"))
    return row
