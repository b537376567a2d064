"""What every part of ``scalar report`` shares: reading files that may be damaged (a
failure becomes :class:`Skip`, the one-line note the page shows instead of the part),
escaping, and the run's config and goal plan."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any


class Skip(Exception):
    """A part of the page that cannot be shown; the message is its one-line note."""


def read_json(path: Path, kind: type = dict) -> Any:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise Skip(f"{path.name}: not found") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        raise Skip(f"{path.name}: unreadable ({type(err).__name__})") from None
    if not isinstance(data, kind):
        raise Skip(f"{path.name}: not a JSON {kind.__name__}")
    return data


def read_jsonl(path: Path) -> list[dict]:
    """The JSON objects of a .jsonl file; damaged lines are left out."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise Skip(f"{path.name}: not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise Skip(f"{path.name}: unreadable ({type(err).__name__})") from None
    records = []
    for line in lines:
        try:
            record = json.loads(line)
        except (ValueError, RecursionError):
            continue
        if isinstance(record, dict):
            records.append(record)
    return records


def esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def run_config(run: Path):
    from scalar.algos.scalar.run_config import TrainRunConfig

    try:
        return TrainRunConfig.from_dict(read_json(run / "config.json"))
    except ValueError as err:
        raise Skip(f"config.json: {err}") from None


def goal_plan(kb: Any, cfg) -> list:
    """The goal's PlanSteps with ``kb``, ephemeral substitution as the run trained."""
    from scalar.planner import plan

    return list(plan(kb, cfg.goal, merge_ephemeral=cfg.ephemeral_substitution).steps)


def plan_text(steps: list) -> str:
    from scalar.planner.render import step_label

    return " → ".join(step_label(s) for s in steps)
