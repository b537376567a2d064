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
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class RunDirError(RuntimeError):
    """A run directory that cannot be created or read."""


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False))
    os.replace(tmp, path)


@dataclass
class RunDir:
    path: Path

    @classmethod
    def create(cls, path: str | Path, config: dict) -> RunDir:
        """Start a new run; refuses a directory that already holds anything."""
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise RunDirError(f"{path} already exists and is not empty; choose another --out")
        path.mkdir(parents=True, exist_ok=True)
        run = cls(path)
        write_json_atomic(path / "config.json", config)
        run.set_status("running")
        return run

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
        try:
            return json.loads((self.path / name).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise RunDirError(f"{self.path / name} is unreadable: {err}") from None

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

    def truncate_metrics(self, update: int) -> None:
        """Drop records past ``update`` (logged after the checkpoint a resume starts from)."""
        kept = [r for r in self.read_metrics() if int(r.get("update", 0)) <= update]
        file = self.path / "metrics.jsonl"
        if not file.is_file():
            return
        tmp = file.with_name(f".{file.name}.tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
        os.replace(tmp, file)

    def append_metrics(self, record: dict) -> None:
        with open(self.path / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(record) + "\n")

    def read_metrics(self) -> list[dict]:
        file = self.path / "metrics.jsonl"
        if not file.is_file():
            return []
        return [json.loads(line) for line in file.read_text().splitlines() if line.strip()]
