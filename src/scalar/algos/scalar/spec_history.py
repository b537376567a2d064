"""The spec versions of a run (RUN_DIR/specs): what analysis changed, when and why.

``scalar history RUN_DIR`` prints them as the paper's Figure 3 in small: each count
the analysis corrected, before and after, with the evidence behind it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class CountChange:
    skill: str
    version: int
    field: str
    """requirements, consumption or gain."""
    factor: str
    before: str | None
    after: str | None
    analyst: str
    evidence: str
    """e.g. "success, 10 executions"."""


def load_versions(run_path: Path) -> list[dict]:
    """Every saved version, in the order they were written."""
    folder = Path(run_path) / "specs"
    files = sorted(folder.glob("*.v*.json"), key=lambda p: p.stat().st_mtime_ns)
    return [json.loads(p.read_text()) for p in files]


def count_changes(run_path: Path) -> list[CountChange]:
    rows = []
    for version in load_versions(run_path):
        evidence = version.get("evidence", {})
        where = f"{evidence.get('kind', '?')}, {len(evidence.get('executions', []))} executions"
        if evidence.get("trained"):
            where += " (trained skill)"
        for field, changes in version.get("diff", {}).items():
            for factor, (before, after) in changes.items():
                rows.append(
                    CountChange(
                        version["skill"],
                        version["version"],
                        field,
                        factor,
                        before,
                        after,
                        version.get("analyst", "?"),
                        where,
                    )
                )
    return rows
