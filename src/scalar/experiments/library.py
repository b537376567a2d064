"""The trained skill library of a SCALAR run: specs, expert params and per-skill records.

Saved after every skill under RUN_DIR/library/ (atomically: written to a temporary
directory, then renamed), so ``scalar resume`` and ``scalar eval`` need nothing else:

    library/
      library.json   format version, MoE config, KB (specs as trained), skill records
      params/        orbax checkpoint of the SCALAR-FC parameters
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import jax

from scalar.rl.checkpoint import CheckpointError
from scalar.rl.moe import MoEConfig

LIBRARY_FORMAT = 1


@dataclass
class SkillRecord:
    """What training one skill produced."""

    skill: str
    skill_id: int
    n: int
    plan: list[tuple[str, int]]
    """The prerequisite chain it trained with, target last."""
    frames: int
    wall_time_s: float
    success_rate: float
    graduated: bool
    target_frame_fraction: float
    restarts: int = 0


@dataclass
class Library:
    moe: MoEConfig
    kb: dict
    """The knowledge base as JSON, with any refined specs."""
    records: list[SkillRecord] = field(default_factory=list)
    params: Any = None

    @property
    def trained(self) -> set[str]:
        return {r.skill for r in self.records}


def save_library(path: Path, library: Library) -> None:
    import orbax.checkpoint as ocp

    path = Path(path).absolute()
    tmp = path.with_name(f".tmp-{path.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if library.params is not None:  # None: no skill trained yet, only the KB changed
        ckpt = ocp.StandardCheckpointer()
        ckpt.save(tmp / "params", jax.device_get(library.params))
        ckpt.wait_until_finished()
    meta = {
        "format_version": LIBRARY_FORMAT,
        "moe": library.moe.to_dict(),
        "kb": library.kb,
        "records": [asdict(r) for r in library.records],
    }
    (tmp / "library.json").write_text(json.dumps(meta, indent=2))
    old = path.with_name(f".old-{path.name}")
    shutil.rmtree(old, ignore_errors=True)
    if path.exists():
        os.replace(path, old)
    os.replace(tmp, path)
    shutil.rmtree(old, ignore_errors=True)


def load_library(path: Path) -> Library:
    import orbax.checkpoint as ocp

    path = Path(path).absolute()
    meta_file = path / "library.json"
    if not meta_file.is_file():
        raise CheckpointError(f"{path} is not a complete skill library")
    meta = json.loads(meta_file.read_text())
    if meta["records"] and not (path / "params").is_dir():
        raise CheckpointError(f"{path} is not a complete skill library (no params)")
    if meta.get("format_version") != LIBRARY_FORMAT:
        raise CheckpointError(f"{path}: library format {meta.get('format_version')!r} unsupported")
    records = [SkillRecord(**{**r, "plan": [tuple(p) for p in r["plan"]]}) for r in meta["records"]]
    params = None
    if (path / "params").is_dir():
        params = ocp.StandardCheckpointer().restore(path / "params")
    return Library(MoEConfig(**meta["moe"]), meta["kb"], records, params)
