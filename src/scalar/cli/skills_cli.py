"""``scalar plan`` and ``scalar kb ...``: thin wrappers over scalar.planner and scalar.skills.

Bad input (a missing file, bad JSON, an unknown goal, an infeasible plan)
prints one ``error:`` line on stderr and exits with code 2. ``kb validate``
lists every problem it finds and exits with 1 when any is an error.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import typer

from scalar.symbolic.registry import ENV_NAMES

if TYPE_CHECKING:
    from scalar.skills.schema import KnowledgeBase


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def _load(kb_path: Path | None, env: str) -> KnowledgeBase:
    from scalar.skills.kb import KBError, bundled_kb_path, load_kb

    if env not in ENV_NAMES:
        _fail(f"unknown env {env!r}; choose one of {', '.join(ENV_NAMES)}")
    source = kb_path if kb_path is not None else bundled_kb_path(env)
    try:
        kb = load_kb(source)
    except KBError as error:
        errors = [p for p in error.problems if p.severity == "error"]
        first = f"; first: {errors[0]}" if errors else ""
        hint = f" (run: scalar kb validate {source})" if len(errors) > 1 else ""
        _fail(f"{source}: invalid KB, {len(errors)} error(s){first}{hint}")
    if kb.env != env:
        _fail(f"{source} is a KB for env {kb.env!r}, but --env is {env!r}")
    return kb


def plan_command(
    goal: str = typer.Option(
        ...,
        "--goal",
        help="collect_diamond, wood>=5, iron_pickaxe, unlock_gnomish_ladder, or a skill name.",
    ),
    env: str = typer.Option("classic", "--env", help="classic (Craftax-Classic) or craftax."),
    kb_path: Path | None = typer.Option(
        None, "--kb", help="KB file (default: the bundled hand-written KB of --env)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the plan as JSON."),
    merge_ephemeral: bool = typer.Option(
        False,
        "--merge-ephemeral",
        help="Fold ephemeral skills (Place Table) into each skill that needs them (paper D.2).",
    ),
) -> None:
    """Plan GOAL: each (skill, n) step with the inventory after it, and the totals collected."""
    from scalar.planner import GoalError, PlanningError, parse_goal, plan
    from scalar.planner.render import plan_dict, plan_text
    from scalar.symbolic.registry import get_registry

    kb = _load(kb_path, env)
    registry = get_registry(env)
    try:
        parsed = parse_goal(goal, kb, registry)
        result = plan(kb, parsed, merge_ephemeral=merge_ephemeral, registry=registry)
    except (GoalError, PlanningError) as error:
        _fail(str(error))
    if as_json:
        typer.echo(
            json.dumps({"kb": str(kb_path or f"bundled:{env}"), **plan_dict(result)}, indent=2)
        )
        return
    label = f"KB {kb_path}" if kb_path else f"the bundled {env} KB (hand-written)"
    typer.echo(plan_text(result, label, goal))


def validate_command(
    path: Path = typer.Argument(..., help="KB JSON file to check."),
    goals: list[str] = typer.Option(
        [], "--goal", help="Also check this goal is reachable (repeatable)."
    ),
) -> None:
    """Report every problem of a KB at once: fields, expressions, keys, cycles, goals, and 3.1 filtering."""
    from scalar.planner import graph_problems, validate_skills
    from scalar.skills.kb import KBError, kb_problems, partial_kb, read_kb_json

    try:
        data = read_kb_json(path)
    except KBError as error:
        _fail(f"{path}: {error.problems[0].message}")
    kb, problems = kb_problems(data)
    checked = kb or partial_kb(data)
    if checked is not None:
        problems += graph_problems(checked, extra_goals=goals)
    errors = [p for p in problems if p.severity == "error"]
    warnings = len(problems) - len(errors)
    count = f"{len(checked.skills)} skills" if checked is not None else "no usable skills"
    typer.echo(f"{path}: {count}; {len(errors)} error(s), {warnings} warning(s)")
    for problem in problems:
        typer.echo(f"  {problem}")
    if checked is not None:
        report = validate_skills(checked)
        typer.echo(
            f"section 3.1 filtering: {len(report.accepted)} kept, {len(report.discarded)} discarded"
        )
        for item in report.discarded:
            typer.echo(f"  discarded {item.skill!r}: {item.reason}")
    if errors:
        raise typer.Exit(1)


def schema_command(
    skill: bool = typer.Option(False, "--skill", help="Schema of one skill instead of a whole KB."),
    env: str | None = typer.Option(
        None, "--env", help="Restrict skill keys to this env's factors."
    ),
) -> None:
    """Print the JSON Schema of a KB (or of one skill), for LLM structured output."""
    from scalar.skills.schema import kb_json_schema, skill_json_schema
    from scalar.symbolic.registry import get_registry

    if env is not None and env not in ENV_NAMES:
        _fail(f"unknown env {env!r}; choose one of {', '.join(ENV_NAMES)}")
    names = [f.name for f in get_registry(env).factors if f.kind != "closest"] if env else None
    schema = skill_json_schema(names) if skill else kb_json_schema()
    typer.echo(json.dumps(schema, indent=2))


def register(app: typer.Typer) -> None:
    """Add ``plan`` and the ``kb`` sub-app (``validate``, ``schema``) to ``app``."""
    app.command("plan")(plan_command)
    kb_app = typer.Typer(
        help="Knowledge-base files: check them, print their schema.", no_args_is_help=True
    )
    kb_app.command("validate")(validate_command)
    kb_app.command("schema")(schema_command)
    app.add_typer(kb_app, name="kb")
