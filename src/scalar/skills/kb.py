"""Knowledge-base files: strict loading, every problem at once, and the bundled KBs.

``kb_problems`` reports all structural problems (from one pydantic pass) and
all factor-name problems (against the env's registry) together, each with the
field path that holds it, e.g. ``skills[4].requirements.wod``. ``load_kb`` is
the strict front door: any error and it raises :class:`KBError` listing them.
Graph problems (cycles, unreachable goals) are the planner's job
(:mod:`scalar.planner.validate`); they do not stop a KB from loading.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Literal

from pydantic import ValidationError

from scalar.skills.expressions import CountExpr
from scalar.skills.schema import TERMINATION_SPARSE, KnowledgeBase, SkillSpec
from scalar.symbolic.registry import ENV_NAMES, INVENTORY_CAP, FactorRegistry, get_registry

DATA_ROOT: Traversable = resources.files("scalar") / "data"
"""Bundled tutorials (``tutorials/*.md``) and KBs (``kb/*.json``)."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a KB, located by its field path."""

    path: str
    message: str
    severity: Literal["error", "warning"] = "error"
    skill: str | None = None
    """Name of the skill the path is inside, when known (for readable reports)."""

    def __str__(self) -> str:
        where = f"{self.path} ({self.skill})" if self.skill else self.path
        tag = "warning: " if self.severity == "warning" else ""
        return f"{where}: {tag}{self.message}"


class KBError(ValueError):
    """A KB that failed strict loading; ``problems`` holds every error found."""

    def __init__(self, problems: list[Problem], source: str = "<kb>") -> None:
        self.problems = problems
        self.source = source
        errors = [p for p in problems if p.severity == "error"]
        lines = "\n".join(f"  {p}" for p in errors)
        super().__init__(f"{source}: {len(errors)} problem(s) in the knowledge base:\n{lines}")


def format_loc(loc: tuple[int | str, ...]) -> str:
    """``('skills', 3, 'requirements', 'wood')`` -> ``skills[3].requirements.wood``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part == "[key]":
            out += "[key]"
        else:
            out += f".{part}" if out else str(part)
    return out or "$"


def _pydantic_problems(error: ValidationError, data: Any) -> list[Problem]:
    problems = []
    for item in error.errors(include_url=False):
        loc = tuple(item["loc"])
        message = str(item["msg"]).removeprefix("Value error, ")
        if item["type"] == "extra_forbidden":
            message = f"unknown field {str(loc[-1])!r} (typo?)"
        elif item["type"] == "missing":
            message = "missing required field"
        elif "input" in item and item["type"] not in ("value_error",):
            message = f"{message} (got {_short(item['input'])})"
        problems.append(Problem(format_loc(loc), message, skill=_skill_name_at(data, loc)))
    return problems


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _skill_name_at(data: Any, loc: tuple[int | str, ...]) -> str | None:
    if len(loc) >= 2 and loc[0] == "skills" and isinstance(loc[1], int):
        skills = data.get("skills") if isinstance(data, dict) else None
        if isinstance(skills, list) and loc[1] < len(skills) and isinstance(skills[loc[1]], dict):
            name = skills[loc[1]].get("skill_name")
            return name if isinstance(name, str) else None
    return None


def _factor_problem(registry: FactorRegistry, key: str) -> str | None:
    """Why ``key`` cannot be a gain/requirement/consumption key, or None if it can."""
    if key not in registry:
        try:
            registry[key]
        except KeyError as error:
            return str(error)
    if registry[key].kind == "closest":
        return f"{key!r} is a distance; use it in termination or reward, not as a count"
    return None


def _count_problems(spec: SkillSpec, registry: FactorRegistry, path: str) -> list[Problem]:
    """Unknown keys, gain types, caps, and requirements ⊇ consumption."""
    out: list[Problem] = []
    name = spec.skill_name

    def add(where: str, message: str, severity: Literal["error", "warning"] = "error") -> None:
        out.append(Problem(f"{path}.{where}", message, severity, name))

    for field in ("gain", "requirements", "consumption"):
        for key in getattr(spec, field):
            if (why := _factor_problem(registry, key)) is not None:
                add(f"{field}.{key}", why)
    for key, gain in spec.gain.items():
        if key in registry and (factor := registry[key]).kind != "closest":
            if gain.type != factor.kind:
                add(
                    f"gain.{key}.type",
                    f"type {gain.type!r} does not match factor kind {factor.kind!r}",
                )
            if factor.cap is not None and gain.expression(1) > factor.cap:
                add(
                    f"gain.{key}.expression",
                    f"gains {gain.expression(1)} at n=1, above the cap {factor.cap}",
                )
    for key, req in spec.requirements.items():
        cap = registry[key].cap if key in registry else None
        if cap is not None and req.ceil(1) > cap:
            add(f"requirements.{key}", f"requires {req.ceil(1)} at n=1, above the cap {cap}")
    for i, cond in enumerate(spec.termination or ()):
        if cond.op == "eq" and cond.target.a == 0 and cond.factor in registry:
            value, cap = cond.target.b, registry[cond.factor].cap
            if value != int(value):
                add(
                    f"termination[{i}].target",
                    f"can never fire: {cond.factor} is a whole number, never {value}",
                )
            elif value < 0 or (cap is not None and value > cap):
                add(
                    f"termination[{i}].target",
                    f"can never fire: {cond.factor} == {value} is outside 0..{cap}",
                )
    for key, cons in spec.consumption.items():
        out.extend(_superset_problem(spec, key, cons, f"{path}.consumption.{key}"))
        if key in registry and _is_durable(registry, key):
            add(f"consumption.{key}", f"consumes durable {key!r}; tools are not used up", "warning")
    return out


def _superset_problem(spec: SkillSpec, key: str, cons: CountExpr, path: str) -> list[Problem]:
    req = spec.requirements.get(key)
    if req is None:
        message = f"consumes {key!r} but does not require it; requirements must be a superset of consumption"
        return [Problem(path, message, skill=spec.skill_name)]
    if cons.a > req.a or cons(1) > req(1):
        message = f"consumes more than it requires ({cons} > requirement {req})"
        return [Problem(path, message, skill=spec.skill_name)]
    return []


def _is_durable(registry: FactorRegistry, key: str) -> bool:
    factor = registry[key]
    return factor.binary or (factor.cap is not None and factor.cap < INVENTORY_CAP)


def _reference_problems(spec: SkillSpec, registry: FactorRegistry, path: str) -> list[Problem]:
    """Factor names used by termination and reward must exist (distances allowed)."""
    refs: list[tuple[str, str]] = []  # derived termination/reward use gain keys, checked already
    if spec.termination is not None:
        refs += [(f"termination[{i}].factor", c.factor) for i, c in enumerate(spec.termination)]
    if spec.reward is not None:
        if spec.reward.sparse != TERMINATION_SPARSE:
            refs.append(("reward.sparse", spec.reward.sparse))
        if spec.reward.dense is not None:
            refs.append(("reward.dense.factor", spec.reward.dense.factor))
    out = []
    for where, key in refs:
        if key not in registry:
            try:
                registry[key]
            except KeyError as error:
                out.append(Problem(f"{path}.{where}", str(error), skill=spec.skill_name))
    return out


def skill_problems(spec: SkillSpec, registry: FactorRegistry, path: str = "skill") -> list[Problem]:
    """Every registry-dependent problem of one parsed skill."""
    return _count_problems(spec, registry, path) + _reference_problems(spec, registry, path)


def _raw_key_problems(raw: Any, registry: FactorRegistry, path: str) -> list[Problem]:
    """Unknown keys and consumption outside requirements, for a skill that did not parse."""
    if not isinstance(raw, dict):
        return []
    name = raw.get("skill_name") if isinstance(raw.get("skill_name"), str) else None
    out = []
    fields = {f: raw.get(f) for f in ("gain", "requirements", "consumption")}
    for field, entries in fields.items():
        if isinstance(entries, dict):
            for key in entries:
                if isinstance(key, str) and (why := _factor_problem(registry, key)) is not None:
                    out.append(Problem(f"{path}.{field}.{key}", why, skill=name))
    required, consumed = fields["requirements"], fields["consumption"]
    if isinstance(consumed, dict):
        for key in consumed:
            if not isinstance(required, dict) or key not in required:
                message = f"consumes {key!r} but does not require it; requirements must be a superset of consumption"
                out.append(Problem(f"{path}.consumption.{key}", message, skill=name))
    return out


def _duplicate_names(skills: list[Any]) -> list[Problem]:
    seen: dict[str, int] = {}
    out = []
    for i, raw in enumerate(skills):
        name = raw.get("skill_name") if isinstance(raw, dict) else None
        if not isinstance(name, str):
            continue
        if name in seen:
            message = f"duplicate skill_name {name!r} (also skills[{seen[name]}])"
            out.append(Problem(f"skills[{i}].skill_name", message, skill=name))
        else:
            seen[name] = i
    return out


def kb_problems(data: Any) -> tuple[KnowledgeBase | None, list[Problem]]:
    """All structural and factor-name problems of raw KB data, and the KB if it parsed."""
    if not isinstance(data, dict):
        return None, [Problem("$", f"a KB must be a JSON object, got {type(data).__name__}")]
    kb: KnowledgeBase | None = None
    try:
        kb = KnowledgeBase.model_validate(data)
        problems: list[Problem] = []
    except ValidationError as error:
        problems = [
            p for p in _pydantic_problems(error, data) if "duplicate skill_name" not in p.message
        ]
    raw_skills = data.get("skills")
    env = data.get("env")
    if isinstance(raw_skills, list):
        problems += _duplicate_names(raw_skills)
        if env in ENV_NAMES:
            registry = get_registry(env)
            for i, raw in enumerate(raw_skills):
                try:
                    spec = SkillSpec.model_validate(raw)
                except ValidationError:  # structure already reported; still check its names
                    problems += _raw_key_problems(raw, registry, f"skills[{i}]")
                    continue
                problems += skill_problems(spec, registry, f"skills[{i}]")
    return kb, problems


def partial_kb(data: Any) -> KnowledgeBase | None:
    """A KB of just the skills that parse (first of each name), for checks on a broken file."""
    if not isinstance(data, dict) or data.get("env") not in ENV_NAMES:
        return None
    if not isinstance(raw_skills := data.get("skills"), list):
        return None
    skills: dict[str, SkillSpec] = {}
    for raw in raw_skills:
        try:
            spec = SkillSpec.model_validate(raw)
        except ValidationError:
            continue
        skills.setdefault(spec.skill_name, spec)
    if not skills:
        return None
    goals = data.get("goals")
    goals = tuple(g for g in goals if isinstance(g, str)) if isinstance(goals, list) else ()
    return KnowledgeBase(
        schema_version=1,
        env=data["env"],
        tutorial="?",
        provenance="?",
        goals=goals,
        skills=tuple(skills.values()),
    )


def parse_kb(data: Any, source: str = "<kb>") -> KnowledgeBase:
    """Strictly parse KB data: raise :class:`KBError` with every error found."""
    kb, problems = kb_problems(data)
    if kb is None or any(p.severity == "error" for p in problems):
        raise KBError(problems, source)
    return kb


MAX_KB_BYTES = 8 * 1024 * 1024
"""Largest KB file read (the bundled ones are a few kB); more is refused unread."""


def _read_bounded(source: Path) -> bytes:
    """A regular file's bytes, at most MAX_KB_BYTES: a FIFO (which would block), a device
    (``/dev/zero`` never ends) or a directory is refused before it is opened."""
    mode = os.stat(source).st_mode
    if not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "not a regular file"
        raise OSError(0, f"{kind}")
    with open(source, "rb") as fh:
        data = fh.read(MAX_KB_BYTES + 1)
    if len(data) > MAX_KB_BYTES:
        raise OSError(0, f"larger than {MAX_KB_BYTES // (1024 * 1024)} MB")
    return data


def read_kb_json(path: str | Path | Traversable) -> Any:
    """The raw JSON of a KB file; anything but a readable UTF-8 JSON file of sensible
    size and depth raises KBError with one problem."""
    source = Path(path) if isinstance(path, str) else path

    def fail(reason: str) -> KBError:
        return KBError([Problem("$", reason)], str(path))

    try:
        data = _read_bounded(source) if isinstance(source, Path) else source.read_bytes()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise fail(f"cannot read file: {reason}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise fail(f"not UTF-8 text (byte {error.start}); save the KB as UTF-8 JSON") from None
    duplicates: list[str] = []

    def pairs(items: list[tuple[str, Any]]) -> dict:
        seen: dict[str, Any] = {}
        for key, value in items:
            if key in seen:
                duplicates.append(key)
            seen[key] = value
        return seen

    try:
        data = json.loads(text, object_pairs_hook=pairs)
    except json.JSONDecodeError as error:
        where = f"line {error.lineno} column {error.colno}"
        raise fail(f"not valid JSON ({error.msg} at {where})") from None
    except RecursionError:
        raise fail("not valid JSON (nested too deeply)") from None
    except ValueError as error:  # e.g. an integer past Python's digit limit
        raise fail(f"not valid JSON ({str(error).splitlines()[0]})") from None
    if duplicates:
        names = ", ".join(repr(k) for k in dict.fromkeys(duplicates))
        raise fail(f"duplicate key(s) {names} in one object (JSON would keep only the last)")
    return data


def load_kb(path: str | Path | Traversable) -> KnowledgeBase:
    """Load and strictly validate a KB file."""
    return parse_kb(read_kb_json(path), str(path))


def kb_to_json(kb: KnowledgeBase) -> str:
    """Canonical JSON text of a KB (expressions in their shortest form)."""
    return kb.model_dump_json(indent=2, exclude_none=True) + "\n"


def bundled_kb_path(env: str) -> Traversable:
    """The hand-written KB bundled for ``env`` (a stand-in for LLM Phase 1-2 output)."""
    if env not in ENV_NAMES:
        raise ValueError(f"unknown env {env!r}; choose one of {', '.join(ENV_NAMES)}")
    return DATA_ROOT / "kb" / f"{env}.json"


def load_bundled_kb(env: str) -> KnowledgeBase:
    return load_kb(bundled_kb_path(env))


def tutorial_text(ref: str) -> str:
    """Text of a bundled tutorial, by env name (``classic``) or reference (``tutorials/classic.md``)."""
    rel = f"tutorials/{ref}.md" if ref in ENV_NAMES else ref
    return (DATA_ROOT / rel).read_text(encoding="utf-8")
