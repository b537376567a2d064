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


def goal_plans(run_path: Path) -> tuple[list[str], list[str]] | None:
    """The goal's plan with the run's starting KB and with its library's KB (as trained,
    ephemeral substitution as the run had it), as ``Skill(n) [+ folded]`` labels; None
    when either cannot be read or planned."""
    from scalar.algos.scalar.run_config import TrainRunConfig, load_run_kb
    from scalar.planner import PlanningError, plan
    from scalar.planner.render import step_label
    from scalar.skills import KBError, parse_kb

    run_path = Path(run_path)
    try:
        cfg = TrainRunConfig.from_dict(json.loads((run_path / "config.json").read_text()))
        meta = json.loads((run_path / "library" / "meta.json").read_text())
        merge = cfg.ephemeral_substitution
        before = plan(load_run_kb(cfg), cfg.goal, merge_ephemeral=merge).steps
        after = plan(parse_kb(meta["kb"]), cfg.goal, merge_ephemeral=merge).steps
    except (OSError, ValueError, KeyError, TypeError, KBError, PlanningError):
        return None
    return [step_label(s) for s in before], [step_label(s) for s in after]


def held_back(run_path: Path) -> list[str]:
    """Revisions analysis refused or held back (analysis.jsonl ``refused``), one line each."""
    path = Path(run_path) / "analysis.jsonl"
    lines = []
    try:
        text = path.read_text(encoding="utf-8") if path.exists() else ""
    except OSError:
        return []
    for raw in text.splitlines():
        try:
            record = json.loads(raw)
        except ValueError:
            continue
        if isinstance(record, dict) and record.get("refused"):
            lines.append(f"{record.get('skill', '?')}: {record['refused']}")
    return lines
