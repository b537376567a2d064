"""The analysis part of ``scalar report``: each count analysis corrected, with its
evidence (``specs/``), and each review (``analysis.jsonl``), as HTML tables."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from scalar.experiments.report_html import note, table
from scalar.experiments.report_io import Skip, esc, read_jsonl

EVIDENCE_CHARS = 200_000
"""An evidence text longer than this is cut (the page stays openable)."""


def expression(value: Any) -> str:
    """``lambda n: 4`` as ``4``: the count a spec field holds."""
    return "—" if value is None else str(value).removeprefix("lambda n:").strip()


def version_rows(version: dict) -> list[str]:
    """The table rows of one spec version: a row per corrected count, the evidence in
    one cell spanning them."""
    changes = []
    diff = version.get("diff") if isinstance(version.get("diff"), dict) else {}
    for field, by_factor in diff.items():
        for factor, change in (by_factor if isinstance(by_factor, dict) else {}).items():
            ok = isinstance(change, list) and len(change) == 2
            before, after = change if ok else ("?", "?")
            changes.append([field, factor, expression(before), expression(after)])
    if not changes:
        return []
    evidence = version.get("evidence") if isinstance(version.get("evidence"), dict) else {}
    executions = evidence.get("executions")
    summary = f"{evidence.get('kind', 'evidence')}, {len(executions or [])} executions"
    text = str(version.get("evidence_text") or "(no evidence text)")[:EVIDENCE_CHARS]
    head = [version.get("skill", "?"), version.get("version", "?"), version.get("analyst", "?")]
    span = f' rowspan="{len(changes)}"'
    rows = []
    for i, change in enumerate(changes):
        cells = "".join(f"<td>{esc(c)}</td>" for c in change)
        if i == 0:
            lead = "".join(f"<td{span}>{esc(c)}</td>" for c in head)
            proof = f"<details><summary>{esc(summary)}</summary><pre>{esc(text)}</pre></details>"
            cells = lead + cells + f"<td{span}>{proof}</td>"
        rows.append(f"<tr>{cells}</tr>")
    return rows


def corrections_html(run: Path) -> str:
    """Every count analysis corrected (RUN_DIR/specs/*.vN.json), with its evidence."""
    from scalar.algos.scalar.spec_history import load_versions

    if not (run / "specs").is_dir():
        raise Skip("specs/: none (analysis changed nothing, or was off)")
    skipped: list[str] = []
    rows = [row for v in load_versions(run, skipped) for row in version_rows(v)]
    parts = [note(f"unreadable spec versions left out: {', '.join(skipped)}")] if skipped else []
    if not rows:
        return "\n".join([*parts, note("no corrected counts")])
    header = ["skill", "version", "analyst", "field", "factor", "before", "after", "evidence"]
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>")
    return "\n".join(parts)


def reviews_html(run: Path) -> str:
    """One row per review: what was looked at, by whom, what changed or was held back."""
    records = read_jsonl(run / "analysis.jsonl")
    keys = ("skill", "kind", "trained", "executions", "analyst", "changed")
    rows = []
    for i, r in enumerate(records, 1):
        reasons = r.get("reasons")
        reasons = "; ".join(map(str, reasons)) if isinstance(reasons, list) else reasons or ""
        rows.append([i, *(r.get(k, "") for k in keys), reasons, r.get("refused") or ""])
    header = ["#", *keys, "reasons", "held back"]
    return table(header, rows) if rows else note("analysis.jsonl: no reviews")
