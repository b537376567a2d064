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


def load_versions(run_path: Path, skipped: list[str] | None = None) -> list[dict]:
    """Every saved version, in the order they were written. Files that are not a JSON
    object (edited by hand, truncated) are left out and named in ``skipped``."""
    folder = Path(run_path) / "specs"
    files = sorted(folder.glob("*.v*.json"), key=lambda p: p.stat().st_mtime_ns)
    versions = []
    for file in files:
        try:
            data = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            data = None
        if isinstance(data, dict):
            versions.append(data)
        elif skipped is not None:
            skipped.append(file.name)
    return versions


def count_changes(run_path: Path, skipped: list[str] | None = None) -> list[CountChange]:
    """Every corrected count; versions whose fields are not what analysis writes are
    left out and named in ``skipped``."""
    rows = []
    for version in load_versions(run_path, skipped):
        try:
            rows.extend(_changes(version))
        except (AttributeError, KeyError, TypeError, ValueError):
            if skipped is not None:
                skipped.append(f"{version.get('skill', '?')} v{version.get('version', '?')}")
    return rows


def _changes(version: dict) -> list[CountChange]:
    evidence = version.get("evidence", {})
    where = f"{evidence.get('kind', '?')}, {len(evidence.get('executions', []))} executions"
    if evidence.get("trained"):
        where += " (trained skill)"
    rows = []
    for field, changes in version.get("diff", {}).items():
        for factor, (before, after) in changes.items():
            rows.append(
                CountChange(
                    str(version["skill"]),
                    int(version["version"]),
                    str(field),
                    str(factor),
                    None if before is None else str(before),
                    None if after is None else str(after),
                    str(version.get("analyst", "?")),
                    where,
                )
            )
    return rows
