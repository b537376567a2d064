"""The trained skill library of a SCALAR run: specs, expert params and per-skill records.

Saved after every skill under RUN_DIR/library/ by the one checkpoint writer
(``scalar.rl.checkpoint``: a temporary directory renamed into place), so ``scalar resume`` and ``scalar eval`` need nothing else:

    library/
      meta.json      format versions, MoE config, KB (specs as trained), skill records
      params/        orbax checkpoint of the network's parameters

``backbone`` (meta.json) says which network the params belong to: absent, SCALAR-FC
(the MoE dict); ``trxl``, SCALAR-TRXL (``{"backbone": ..., "heads": ...}``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from scalar.algos.scalar.moe import MoEConfig
from scalar.algos.scalar.network import BackboneConfig
from scalar.rl.checkpoint import CheckpointError, read_item, read_meta, resolve, write_checkpoint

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
    """Its training success reached ``graduate_at`` (the goal's too: it trains on
    toward ``goal_success``, but a goal at 98% rests on no ungraduated skill)."""
    target_frame_fraction: float
    restarts: int = 0
    retrains: int = 0
    """Extra budgets it trained for below graduation (Algorithm 1; ``max_retrains``)."""
    reshapes: int = 0
    """Revisions of its reward alone that it trained through (``max_reshapes``)."""


@dataclass
class Library:
    moe: MoEConfig
    kb: dict
    """The knowledge base as JSON, with any refined specs."""
    records: list[SkillRecord] = field(default_factory=list)
    params: Any = None
    backbone: BackboneConfig | None = None
    """None: SCALAR-FC."""
    restarts: dict[str, int] = field(default_factory=dict)
    """Restarts spent per skill (revisions of its spec while it trained), kept across
    ``scalar resume`` so that the restart bound holds for the whole run."""
    reshapes: dict[str, int] = field(default_factory=dict)
    """Reward-only revisions spent per skill (``max_reshapes``), kept the same way."""

    @property
    def trained(self) -> set[str]:
        return {r.skill for r in self.records}


def save_library(path: Path, library: Library) -> None:
    """Write the library atomically (the one checkpoint writer); params may be None when
    only the KB changed before any skill trained."""
    items = {} if library.params is None else {"params": library.params}
    meta = {
        "algo": "scalar",
        "library_format": LIBRARY_FORMAT,
        "moe": library.moe.to_dict(),
        "kb": library.kb,
        "records": [asdict(r) for r in library.records],
        "restarts": dict(library.restarts),
        "reshapes": dict(library.reshapes),
    }
    if library.backbone is not None and library.backbone.kind != "fc":
        meta["backbone"] = library.backbone.to_dict()
    write_checkpoint(path, items, meta)


def load_library(path: Path) -> Library:
    """The library saved at ``path``; CheckpointError says what is missing or wrong."""
    path = Path(path)
    meta = read_meta(path)
    if meta.get("library_format") != LIBRARY_FORMAT:
        raise CheckpointError(f"{path}: library format {meta.get('library_format')!r} unsupported")
    try:
        records = [
            SkillRecord(**{**r, "plan": [tuple(p) for p in r["plan"]]}) for r in meta["records"]
        ]
        moe = MoEConfig(**meta["moe"])
        backbone = BackboneConfig(**meta["backbone"]) if "backbone" in meta else None
        restarts = {str(k): int(v) for k, v in dict(meta.get("restarts", {})).items()}
        reshapes = {str(k): int(v) for k, v in dict(meta.get("reshapes", {})).items()}
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: unreadable library ({type(err).__name__}: {err})") from None
    params = read_item(path, "params") if records or (resolve(path) / "params").is_dir() else None
    return Library(moe, meta["kb"], records, params, backbone, restarts, reshapes)
