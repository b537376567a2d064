"""A run lives in one directory that holds everything to evaluate or report on it.

Layout::

    RUN_DIR/
      config.json      fully resolved config (written once, at creation)
      status.json      {"state": "running" | "finished" | "failed", ...}
      metrics.jsonl    one JSON object per logged update
      checkpoints/N/   policy checkpoints (see scalar.rl.checkpoint)
      tb/              TensorBoard events
      eval.json        written by ``scalar eval``

A run counts as finished only once status.json says so; that is written last.

One process owns a run at a time: ``create`` and ``acquire`` take an exclusive lock
on ``RUN_DIR/.lock`` (``flock``), which the kernel drops when the owner exits, however
it exits, so a run whose process died can be resumed and a live one cannot.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LOCK_NAME = ".lock"


class RunDirError(RuntimeError):
    """A run directory that cannot be created or read."""


def _umask() -> int:
    umask = os.umask(0o022)  # the only way to read it is to set it
    os.umask(umask)
    return umask


FILE_MODE = 0o666 & ~_umask()
"""The mode a plain ``open`` gives a new file in this process (read once, at import, so
that no later thread sees the umask while it is swapped)."""


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` (UTF-8) into ``path`` through a temporary file of a unique name, renamed
    into place: a reader sees the old file or the new one, never half of one. The file
    gets the mode a plain ``open`` would give it (``mkstemp`` makes 0600 files, which a
    colleague or a web server could not read)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False))


def finite_json(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None: strict JSON (bare ``NaN``,
    which ``json`` writes by default, is not JSON and breaks other readers)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value


def _holds_anything(path: Path) -> bool:
    return any(p.name != LOCK_NAME for p in path.iterdir())


@dataclass
class RunDir:
    path: Path
    _lock: int | None = field(default=None, repr=False, compare=False)

    @classmethod
    def create(cls, path: str | Path, config: dict) -> RunDir:
        """Start a new run, owned by this process; refuses a directory that already holds
        anything (also when another process creates a run there at the same moment)."""
        path = Path(path)
        taken = RunDirError(f"{path} already exists and is not empty; choose another --out")
        if path.exists() and (not path.is_dir() or _holds_anything(path)):
            raise taken
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RunDirError(f"{path}: cannot create the run directory ({err.strerror})") from None
        run = cls(path)
        try:
            run.acquire()
        except RunDirError:
            raise taken from None
        if _holds_anything(path):  # another process got here first, then let go
            run.release()
            raise taken
        write_json_atomic(path / "config.json", config)
        run.set_status("running")
        return run

    def acquire(self) -> RunDir:
        """Make this process the run's only writer; RunDirError if another one is."""
        if self._lock is not None:
            return self
        lock = self.path / LOCK_NAME
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise RunDirError(f"{self.path}: cannot lock the run ({err.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            owner = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            who = f" (pid {owner})" if owner.isdigit() else ""
            raise RunDirError(f"{self.path} is in use by another scalar process{who}") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock = fd
        return self

    def release(self) -> None:
        """Give up ownership (also done by the kernel when the process exits)."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """An existing run directory, checked for the files every run has."""
        path = Path(path)
        if not path.is_dir():
            raise RunDirError(f"{path} is not a run directory (no such directory)")
        for name in ("config.json", "status.json"):
            if not (path / name).is_file():
                raise RunDirError(f"{path} is not a run directory ({name} missing)")
        run = cls(path)
        run.config  # noqa: B018 - parse now to fail early
        run.status  # noqa: B018
        return run

    def _read(self, name: str) -> dict:
        file = self.path / name
        try:
            data = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError) as err:  # bad JSON, bad UTF-8, too deep
            reason = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise RunDirError(f"{file} is unreadable: {reason}") from None
        if not isinstance(data, dict):
            raise RunDirError(f"{file} is unreadable: a JSON {type(data).__name__}, not an object")
        return data

    @property
    def config(self) -> dict:
        return self._read("config.json")

    @property
    def algo(self) -> str:
        """The registry name config.json records; RunDirError if there is none."""
        config = self.config
        algo = config.get("algo") if isinstance(config, dict) else None
        if not isinstance(algo, str):
            raise RunDirError(f"{self.path}: config.json names no algorithm ('algo')")
        return algo

    @property
    def status(self) -> dict:
        return self._read("status.json")

    def set_status(self, state: str, **fields: Any) -> None:
        write_json_atomic(self.path / "status.json", {"state": state, **fields})

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    def checkpoint_path(self, update: int) -> Path:
        return self.checkpoints_dir / f"{update:08d}"

    def latest_checkpoint(self) -> Path | None:
        if not self.checkpoints_dir.is_dir():
            return None
        done = sorted(
            p for p in self.checkpoints_dir.iterdir() if p.is_dir() and not p.name.startswith(".")
        )
        return done[-1] if done else None

    def require_finished(self) -> Path:
        """The final checkpoint of a finished run, or RunDirError saying why not."""
        state = self.status.get("state")
        if state != "finished":
            raise RunDirError(f"{self.path} is not a finished run (status: {state})")
        ckpt = self.latest_checkpoint()
        if ckpt is None:
            raise RunDirError(f"{self.path} has no checkpoint")
        return ckpt

    def prune_checkpoints(self, keep: int) -> None:
        """Delete all but the ``keep`` most recent complete checkpoints."""
        import shutil

        if not self.checkpoints_dir.is_dir() or keep < 1:
            return
        done = sorted(
            p for p in self.checkpoints_dir.iterdir() if p.is_dir() and not p.name.startswith(".")
        )
        for old in done[:-keep]:
            shutil.rmtree(old, ignore_errors=True)

    def truncate_metrics(self, update: int | None = None, *, frames: int | None = None) -> None:
        """Drop records past ``update`` (a baseline's) or past ``frames`` (SCALAR's, whose
        records count frames over the run): logged after the checkpoint a resume starts
        from, they are trained again."""
        if frames is not None:
            kept = [r for r in self.read_metrics() if int(r.get("frames", 0)) <= frames]
        else:
            kept = [r for r in self.read_metrics() if int(r.get("update", 0)) <= (update or 0)]
        file = self.path / "metrics.jsonl"
        if not file.is_file():
            return
        write_text_atomic(file, "".join(json.dumps(r) + "\n" for r in kept))

    def append_metrics(self, record: dict) -> None:
        self._append("metrics.jsonl", record)

    def read_metrics(self) -> list[dict]:
        return self._read_lines("metrics.jsonl")

    # -- evals.jsonl: the curves (fresh-world evaluations during training) ------------
    def append_eval(self, record: dict) -> None:
        self._append("evals.jsonl", record)

    def read_evals(self) -> list[dict]:
        return self._read_lines("evals.jsonl")

    def truncate_evals(self, frames: int) -> None:
        """Drop evaluations past ``frames`` (made after the point a resume starts from)."""
        file = self.path / "evals.jsonl"
        if file.is_file():
            kept = [r for r in self.read_evals() if int(r.get("frames", 0)) <= frames]
            write_text_atomic(file, "".join(json.dumps(r) + "\n" for r in kept))

    def _append(self, name: str, record: dict) -> None:
        with open(self.path / name, "a") as fh:
            fh.write(json.dumps(finite_json(record), allow_nan=False) + "\n")

    def _read_lines(self, name: str) -> list[dict]:
        file = self.path / name
        if not file.is_file():
            return []
        return [json.loads(line) for line in file.read_text().splitlines() if line.strip()]
