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
    max_skills: int = typer.Option(32, help="K_max: the most skills a run allocates experts for."),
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
        positions, named = _file_positions(data)
        kept = {s.skill_name for s in checked.skills}
        unparsed = [n for n in named if n not in kept]
        problems += graph_problems(
            checked,
            extra_goals=goals,
            positions=positions,
            unparsed=unparsed,
            max_skills=max_skills,
        )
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


def _file_positions(data) -> tuple[dict[str, int], list[str]]:
    """Each skill's index in the file (first of a name), and every name in file order."""
    positions: dict[str, int] = {}
    raw = data.get("skills") if isinstance(data, dict) else None
    for i, skill in enumerate(raw if isinstance(raw, list) else []):
        name = skill.get("skill_name") if isinstance(skill, dict) else None
        if isinstance(name, str):
            positions.setdefault(name, i)
    return positions, list(positions)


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


def _sidecars(out: Path) -> dict[str, Path]:
    """Files written next to ``--out``: the report, the default cache and the call log."""
    stem = out.with_suffix("") if out.suffix == ".json" else out
    return {
        "report": stem.with_name(stem.name + ".report.json"),
        "cache": stem.with_name(stem.name + ".llm-cache.sqlite"),
        "log": stem.with_name(stem.name + ".llm-calls.jsonl"),
    }


def _write_atomic(path: Path, text: str) -> None:
    """Write via a temp file in the same folder and rename: no half-written file, ever."""
    from scalar.experiments.rundir import write_text_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text)


def _bundled_copy(env: str) -> KnowledgeBase:
    """The bundled hand-written KB, its provenance saying it was copied, not proposed."""
    from scalar.skills.kb import bundled_kb_path, load_bundled_kb

    kb = load_bundled_kb(env)
    note = (
        f"Copied by `scalar kb propose --llm none` from the bundled hand-written KB "
        f"scalar/data/kb/{bundled_kb_path(env).name}; no LLM was called. Original provenance: "
    )
    return kb.model_copy(update={"provenance": note + kb.provenance})


def _summary(report: dict) -> str:
    """A short plain-text table: each skill kept or discarded (with why), then usage."""
    rows = [(name, "kept", "") for name in report.get("kept", ())]
    rows += [
        (d["skill"], "discarded", f"{d['phase']}: {d['reason']}")
        for d in report.get("discarded", ())
    ]
    width = max([len(r[0]) for r in rows] + [5])
    lines = [f"{'skill':<{width}}  {'status':<9}  why"]
    lines += [f"{n:<{width}}  {s:<9}  {w[:110]}" for n, s, w in rows]
    usage = report.get("usage") or {}
    phases = usage.get("phases") or {}
    tokens_in = sum(p.get("input_tokens", 0) for p in phases.values())
    tokens_out = sum(p.get("output_tokens", 0) for p in phases.values())
    calls = sum(p.get("calls", 0) for p in phases.values())
    cached = sum(p.get("cached", 0) for p in phases.values())
    lines.append(
        f"{len(report.get('kept', ()))} kept, {len(report.get('discarded', ()))} discarded; "
        f"{calls} LLM calls ({cached} cached, {usage.get('network_calls', 0)} network), "
        f"tokens in {tokens_in} / out {tokens_out}, cost ${usage.get('cost_usd', 0.0):.4f}"
    )
    return "\n".join(lines)


def _llm_proposal(
    env: str, tutorial: Path | None, side: dict[str, Path], client_options: dict, max_repairs: int
) -> tuple[KnowledgeBase, dict]:
    """(kb, report dict) from the LLM pipeline, or one ``error:`` line and exit 2."""
    from scalar.llm import make_client
    from scalar.llm.base import LLMError
    from scalar.llm.proposer import ProposalError, propose_kb
    from scalar.skills.kb import tutorial_text

    try:
        text = tutorial.read_text(encoding="utf-8") if tutorial else tutorial_text(env)
    except (OSError, UnicodeDecodeError) as error:
        _fail(f"{tutorial}: cannot read the tutorial ({error})")
    try:
        client = make_client(**client_options)
    except (ValueError, LLMError) as error:  # a bad spec, an unusable cache
        _fail(str(error).splitlines()[0])
    try:
        result = propose_kb(
            client,
            env,
            text,
            max_repairs=max_repairs,
            progress=lambda m: typer.echo(m, err=True),
            tutorial_ref=str(tutorial) if tutorial else None,
        )
    except ProposalError as error:
        if error.report is not None:
            _write_atomic(side["report"], json.dumps(error.report.to_dict(), indent=2) + "\n")
            typer.echo(_summary(error.report.to_dict()), err=True)
        _fail(str(error))
    except LLMError as error:
        cache = client_options["cache_path"]
        _fail(f"{error} (answers so far are cached in {cache}; rerun the same command to resume)")
    return result.kb, result.report.to_dict()


def _bundled_proposal(env: str, tutorial: Path | None) -> tuple[KnowledgeBase, dict]:
    """``--llm none``: the bundled KB and a report that says so."""
    if tutorial is not None:
        typer.echo("note: --tutorial is not used with --llm none", err=True)
    kb = _bundled_copy(env)
    typer.echo(f"--llm none: copying the bundled hand-written {env} KB (no LLM call)")
    report = {
        "env": env,
        "model": "none",
        "source": f"bundled:{env}",
        "kept": [s.skill_name for s in kb.skills],
        "discarded": [],
        "usage": {},
    }
    return kb, report


def propose_command(
    out: Path = typer.Option(..., "--out", help="Where to write the KB JSON."),
    env: str = typer.Option("classic", "--env", help="classic (Craftax-Classic) or craftax."),
    tutorial: Path | None = typer.Option(
        None, "--tutorial", help="Tutorial text (default: the bundled guide of --env)."
    ),
    llm: str = typer.Option(
        "none", "--llm", help="openai:MODEL, anthropic:MODEL, or none (copy the bundled KB)."
    ),
    llm_base_url: str | None = typer.Option(None, "--llm-base-url", help="API base URL."),
    llm_offline: bool = typer.Option(
        False, "--llm-offline", help="Replay from the cache only; a miss is an error."
    ),
    llm_budget_usd: float | None = typer.Option(
        None, "--llm-budget-usd", help="Refuse calls that could pass this spend (USD)."
    ),
    llm_cache: Path | None = typer.Option(
        None, "--llm-cache", help="Response cache (default: OUT's name + .llm-cache.sqlite)."
    ),
    llm_price_in: float | None = typer.Option(
        None, "--llm-price-in", help="USD per 1M input tokens (a model the price table lacks)."
    ),
    llm_price_out: float | None = typer.Option(
        None, "--llm-price-out", help="USD per 1M output tokens."
    ),
    max_repairs: int = typer.Option(2, "--max-repairs", help="Repair turns per invalid answer."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out."),
) -> None:
    """Propose a KB from a tutorial with an LLM (paper 3.1, Appendix E); also writes OUT.report.json."""
    from scalar.skills.kb import kb_to_json

    if env not in ENV_NAMES:
        _fail(f"unknown env {env!r}; choose one of {', '.join(ENV_NAMES)}")
    if out.is_dir():
        _fail(f"--out {out} is a directory; give a file name such as {out / 'kb.json'}")
    side = _sidecars(out)
    for path in (out, side["report"]):
        if path.exists() and not force:
            _fail(f"{path} already exists; pass --force to overwrite it")
    if max_repairs < 0:
        _fail(f"--max-repairs must be >= 0, got {max_repairs}")
    if llm.strip().lower() == "none":
        kb, report = _bundled_proposal(env, tutorial)
    else:
        options = dict(
            spec=llm,
            base_url=llm_base_url,
            cache_path=llm_cache or side["cache"],
            log_path=side["log"],
            offline=llm_offline,
            budget_usd=llm_budget_usd,
            price_in=llm_price_in,
            price_out=llm_price_out,
        )
        kb, report = _llm_proposal(env, tutorial, side, options, max_repairs)
    _write_atomic(side["report"], json.dumps(report, indent=2) + "\n")
    _write_atomic(out, kb_to_json(kb))
    typer.echo(_summary(report))
    typer.echo(f"wrote {out} ({len(kb.skills)} skills) and {side['report']}")


def register(app: typer.Typer) -> None:
    """Add ``plan`` and the ``kb`` sub-app (``validate``, ``schema``, ``propose``) to ``app``."""
    app.command("plan")(plan_command)
    kb_app = typer.Typer(
        help="Knowledge-base files: check them, print their schema, propose one with an LLM.",
        no_args_is_help=True,
    )
    kb_app.command("validate")(validate_command)
    kb_app.command("schema")(schema_command)
    kb_app.command("propose")(propose_command)
    app.add_typer(kb_app, name="kb")
