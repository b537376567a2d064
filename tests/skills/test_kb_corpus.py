"""A corpus of malformed KBs: each is rejected with a message that names the field."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from scalar.skills.kb import KBError, kb_problems, load_kb, parse_kb

MALFORMED_DIR = Path(__file__).resolve().parents[1] / "data" / "kb" / "malformed"


def base_kb() -> dict[str, Any]:
    """A small valid Classic KB that each corpus entry breaks in one way."""
    return {
        "schema_version": 1,
        "env": "classic",
        "tutorial": "tutorials/classic.md",
        "provenance": "test fixture",
        "goals": ["make_wood_pickaxe"],
        "skills": [
            {
                "skill_name": "Collect Wood",
                "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
            },
            {
                "skill_name": "Place Table",
                "gain": {
                    "achievement:PLACE_TABLE": {"type": "achievement", "expression": "lambda n: 1"}
                },
                "requirements": {"wood": "lambda n: 2"},
                "consumption": {"wood": "lambda n: 2"},
                "ephemeral": True,
                "termination": [
                    {"factor": "closest:CRAFTING_TABLE", "op": "le", "target": "lambda n: 1"}
                ],
            },
            {
                "skill_name": "Make Wood Pickaxe",
                "gain": {
                    "wood_pickaxe": {"type": "inventory", "expression": "lambda n: 1"},
                    "achievement:MAKE_WOOD_PICKAXE": {
                        "type": "achievement",
                        "expression": "lambda n: 1",
                    },
                },
                "requirements": {"wood": "lambda n: 1", "achievement:PLACE_TABLE": "lambda n: 1"},
                "consumption": {"wood": "lambda n: 1"},
                "reward": {
                    "sparse": "wood_pickaxe",
                    "dense": {"factor": "closest:CRAFTING_TABLE", "coefficient": 0.01},
                },
            },
        ],
    }


def _set(path: list[Any], value: Any) -> Callable[[dict], None]:
    def mutate(kb: dict) -> None:
        node = kb
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value

    return mutate


def _delete(path: list[Any]) -> Callable[[dict], None]:
    def mutate(kb: dict) -> None:
        node = kb
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]

    return mutate


S0, S1, S2 = ["skills", 0], ["skills", 1], ["skills", 2]
COND = [*S1, "termination", 0]

# (id, mutation, expected field path, expected words in the message)
CORPUS: list[tuple[str, Callable[[dict], None], str, str]] = [
    ("version", _set(["schema_version"], 2), "schema_version", "Input should be 1"),
    ("env", _set(["env"], "minecraft"), "env", "'classic' or 'craftax'"),
    ("no-skills", _delete(["skills"]), "skills", "missing required field"),
    ("empty-skills", _set(["skills"], []), "skills", "at least 1 item"),
    ("top-typo", _set(["skils"], []), "skils", "unknown field 'skils'"),
    ("skill-not-object", _set(S0, "Collect Wood"), "skills[0]", "valid dictionary"),
    ("no-name", _delete([*S0, "skill_name"]), "skills[0].skill_name", "missing"),
    ("empty-name", _set([*S0, "skill_name"], ""), "skills[0].skill_name", "at least 1 character"),
    ("name-not-str", _set([*S0, "skill_name"], 7), "skills[0].skill_name", "valid string"),
    ("skill-typo", _set([*S0, "prerequisites"], {}), "skills[0].prerequisites", "unknown field"),
    ("empty-gain", _set([*S0, "gain"], {}), "skills[0].gain", "at least 1 item"),
    (
        "gain-type",
        _set([*S0, "gain", "wood", "type"], "tool"),
        "skills[0].gain.wood.type",
        "'inventory'",
    ),
    (
        "gain-no-expr",
        _delete([*S0, "gain", "wood", "expression"]),
        "skills[0].gain.wood.expression",
        "missing",
    ),
    (
        "gain-expr",
        _set([*S0, "gain", "wood", "expression"], "lambda n: n*n"),
        "skills[0].gain.wood.expression",
        "malformed count expression 'lambda n: n*n'",
    ),
    (
        "gain-inject",
        _set([*S0, "gain", "wood", "expression"], "lambda n: __import__('os').getcwd()"),
        "skills[0].gain.wood.expression",
        "unknown name '__import__'",
    ),
    (
        "gain-kind",
        _set([*S0, "gain", "wood", "type"], "achievement"),
        "skills[0].gain.wood.type",
        "does not match factor kind 'inventory'",
    ),
    (
        "gain-cap",
        _set([*S0, "gain", "wood", "expression"], "lambda n: 12"),
        "skills[0].gain.wood.expression",
        "above the cap 9",
    ),
    (
        "gain-unknown",
        _set([*S2, "gain", "wood_pickax"], {"type": "inventory", "expression": "lambda n: 1"}),
        "skills[2].gain.wood_pickax",
        "did you mean 'wood_pickaxe'",
    ),
    (
        "req-expr",
        _set([*S2, "requirements", "wood"], "lambda n: n - 1"),
        "skills[2].requirements.wood",
        "cannot be negative",
    ),
    (
        "req-not-str",
        _set([*S2, "requirements", "wood"], 3),
        "skills[2].requirements.wood",
        "expected a string, got int",
    ),
    (
        "req-unknown",
        _set([*S2, "requirements", "wod"], "lambda n: 1"),
        "skills[2].requirements.wod",
        "did you mean 'wood'",
    ),
    (
        "req-bad-key",
        _set([*S2, "requirements", "Wood!"], "lambda n: 1"),
        "skills[2].requirements.Wood![key]",
        "should match pattern",
    ),
    (
        "req-distance",
        _set([*S2, "requirements", "closest:TREE"], "lambda n: 1"),
        "skills[2].requirements.closest:TREE",
        "is a distance",
    ),
    (
        "req-cap",
        _set([*S2, "requirements", "wood"], "lambda n: 12"),
        "skills[2].requirements.wood",
        "above the cap 9",
    ),
    (
        "cons-expr",
        _set([*S2, "consumption", "wood"], "lambda x: x"),
        "skills[2].consumption.wood",
        "must be named n",
    ),
    (
        "cons-not-required",
        _set([*S2, "consumption", "stone"], "lambda n: 1"),
        "skills[2].consumption.stone",
        "superset of consumption",
    ),
    (
        "cons-too-much",
        _set([*S2, "consumption", "wood"], "lambda n: 3"),
        "skills[2].consumption.wood",
        "consumes more than it requires",
    ),
    ("ephemeral-str", _set([*S1, "ephemeral"], "yes"), "skills[1].ephemeral", "valid boolean"),
    ("term-op", _set([*COND, "op"], "gt"), "skills[1].termination[0].op", "'ge', 'le' or 'eq'"),
    (
        "term-factor",
        _set([*COND, "factor"], "closest:TABLE"),
        "skills[1].termination[0].factor",
        "unknown factor 'closest:TABLE'",
    ),
    (
        "term-target",
        _set([*COND, "target"], "lambda n: open('x')"),
        "skills[1].termination[0].target",
        "unknown name 'open'",
    ),
    ("term-empty", _set([*S1, "termination"], []), "skills[1].termination", "at least 1 item"),
    (
        "term-too-many",
        _set([*S1, "termination"], [{"factor": "wood", "target": "lambda n: 1"}] * 5),
        "skills[1].termination",
        "at most 4 items",
    ),
    (
        "dense-coef",
        _set([*S2, "reward", "dense", "coefficient"], 0.5),
        "skills[2].reward.dense.coefficient",
        "less than or equal to 0.01",
    ),
    (
        "dense-zero",
        _set([*S2, "reward", "dense", "coefficient"], 0),
        "skills[2].reward.dense.coefficient",
        "greater than 0",
    ),
    (
        "sparse-unknown",
        _set([*S2, "reward", "sparse"], "pickaxe"),
        "skills[2].reward.sparse",
        "unknown factor 'pickaxe'",
    ),
    (
        "health-negative",
        _set([*S2, "reward", "health_penalty"], -1),
        "skills[2].reward.health_penalty",
        "greater than or equal to 0",
    ),
    (
        "survival-too-large",
        _set([*S2, "reward", "survival"], 2),
        "skills[2].reward.survival",
        "less than or equal to 1",
    ),
    (
        "duplicate-name",
        _set([*S1, "skill_name"], "Collect Wood"),
        "skills[1].skill_name",
        "duplicate skill_name 'Collect Wood'",
    ),
    ("goal-not-str", _set(["goals"], [3]), "goals[0]", "valid string"),
]


def test_corpus_is_large_enough() -> None:
    assert len(CORPUS) >= 30
    assert len({case[0] for case in CORPUS}) == len(CORPUS)


@pytest.mark.parametrize(("name", "mutate", "path", "words"), CORPUS, ids=[c[0] for c in CORPUS])
def test_malformed_kb_is_rejected_naming_the_field(
    name: str, mutate, path: str, words: str
) -> None:
    data = base_kb()
    mutate(data)
    _, problems = kb_problems(data)
    errors = [p for p in problems if p.severity == "error"]
    matching = [p for p in errors if p.path == path]
    assert matching, f"no error at {path}; got {[str(p) for p in errors]}"
    assert any(words in p.message for p in matching), [p.message for p in matching]
    with pytest.raises(KBError) as info:
        parse_kb(data, source="corpus.json")
    assert path in str(info.value)


def test_base_kb_is_valid() -> None:
    kb, problems = kb_problems(base_kb())
    assert kb is not None and problems == []


def test_not_an_object() -> None:
    _, problems = kb_problems([1, 2])
    assert [p.path for p in problems] == ["$"]


def test_every_problem_is_reported_at_once() -> None:
    data = copy.deepcopy(base_kb())
    for key in (
        "gain-expr",
        "req-unknown",
        "cons-not-required",
        "term-op",
        "dense-coef",
        "gain-kind",
    ):
        next(case for case in CORPUS if case[0] == key)[1](data)
    _, problems = kb_problems(data)
    paths = {p.path for p in problems}
    assert {
        "skills[0].gain.wood.expression",
        "skills[2].requirements.wod",
        "skills[2].consumption.stone",
        "skills[1].termination[0].op",
        "skills[2].reward.dense.coefficient",
    } <= paths


def test_messages_name_the_skill() -> None:
    data = base_kb()
    _set([*S2, "requirements", "wod"], "lambda n: 1")(data)
    _, problems = kb_problems(data)
    assert any(
        str(p).startswith("skills[2].requirements.wod (Make Wood Pickaxe): ") for p in problems
    )


def test_malformed_files_on_disk(tmp_path: Path) -> None:
    files = sorted(MALFORMED_DIR.glob("*.json"))
    assert len(files) >= 3
    for path in files:
        with pytest.raises(KBError) as info:
            load_kb(path)
        assert str(path) in str(info.value)
        assert all(p.path for p in info.value.problems)
    broken = tmp_path / "broken.json"
    broken.write_text('{"schema_version": 1,')
    with pytest.raises(KBError, match="not valid JSON"):
        load_kb(broken)
    with pytest.raises(KBError, match="cannot read file"):
        load_kb(tmp_path / "missing.json")


def test_warning_for_consumed_tool() -> None:
    data = base_kb()
    _set([*S2, "requirements", "wood_pickaxe"], "lambda n: 1")(data)
    _set([*S2, "consumption", "wood_pickaxe"], "lambda n: 1")(data)
    kb, problems = kb_problems(data)
    assert [p.severity for p in problems] == ["warning"]
    assert "durable" in problems[0].message
    assert parse_kb(json.loads(json.dumps(data))) is not None
