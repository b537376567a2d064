"""``scalar plan`` and ``scalar kb ...`` through typer's test runner on a fresh app."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

KB_DIR = Path(__file__).resolve().parents[1] / "data" / "kb"
TRUE_CLASSIC = str(KB_DIR / "classic_true_recipes.json")


def test_plan_bundled_classic_diamond(invoke) -> None:
    result = invoke("plan", "--env", "classic", "--goal", "collect_diamond")
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "hand-written" in out
    assert (
        "Collect Wood(9)" in out and "Make Iron Pickaxe(1)" in out and "Collect Diamond(1)" in out
    )
    assert "Collected: wood 11, stone 12, coal 1, iron 3, diamond 1" in out
    lines = [line for line in out.splitlines() if line.strip()[:2].strip().isdigit()]
    assert len(lines) == 12 and "diamond 1" in lines[-1]  # running inventory after each step


def test_plan_true_kb_totals_as_json(invoke) -> None:
    result = invoke(
        "plan", "--env", "classic", "--goal", "collect_diamond", "--kb", TRUE_CLASSIC, "--json"
    )
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["collected"] == {"wood": 5, "stone": 3, "coal": 1, "iron": 1, "diamond": 1}
    assert data["steps"][0] == {
        "index": 1,
        "skill": "Collect Wood",
        "n": 5,
        "layer": 1,
        "absorbed": [],
        "requirements": {},
        "consumption": {},
        "gain": {"wood": 5, "achievement:COLLECT_WOOD": 1},
        "inventory_after": {"wood": 5},
    }
    assert data["steps"][-1]["skill"] == "Collect Diamond"


def test_plan_merge_flag(invoke) -> None:
    result = invoke("plan", "--goal", "collect_diamond", "--merge-ephemeral", "--json")
    data = json.loads(result.stdout)
    assert data["merge_ephemeral"] is True
    assert data["collected"]["wood"] == 19
    assert all(step["skill"] != "Place Table" for step in data["steps"])


def test_plan_craftax_goals(invoke) -> None:
    for goal in ("enter_dungeon", "unlock_gnomish_ladder", "enter_gnomish_mines"):
        result = invoke("plan", "--env", "craftax", "--goal", goal)
        assert result.exit_code == 0, (goal, result.stderr)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--goal", "collect_dimond"), "did you mean 'collect_diamond'"),
        (("--goal", "wod>=3"), "unknown factor 'wod'"),
        (("--env", "minecraft", "--goal", "x"), "unknown env 'minecraft'"),
        (("--goal", "collect_diamond", "--kb", "no/such/file.json"), "cannot read file"),
        (
            ("--goal", "enter_dungeon", "--env", "craftax", "--kb", TRUE_CLASSIC),
            "KB for env 'classic'",
        ),
        (
            ("--goal", "collect_diamond", "--kb", str(KB_DIR / "malformed" / "many_errors.json")),
            "invalid KB",
        ),
        (("--goal", "collect_diamond", "--kb", str(KB_DIR / "cyclic.json")), "cannot reach"),
        (("--goal", "wood>=" + "9" * 5000), "is too large"),
        (("--goal", "Collect Wood(" + "9" * 100_000 + ")"), "is too large"),
        (("--goal", "Collect Wood(10001)"), "at most 10,000"),
    ],
)
def test_plan_bad_input_is_one_line_and_exit_2(invoke, args, words: str) -> None:
    result = invoke("plan", *args)
    assert result.exit_code == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], result.stderr


def test_kb_validate_clean(invoke) -> None:
    result = invoke("kb", "validate", TRUE_CLASSIC)
    assert result.exit_code == 0
    assert "0 error(s)" in result.stdout and "22 kept, 0 discarded" in result.stdout


def test_kb_validate_reports_every_problem(invoke) -> None:
    result = invoke("kb", "validate", str(KB_DIR / "malformed" / "many_errors.json"))
    assert result.exit_code == 1
    out = result.stdout
    for words in (
        "skills[2].requirements.wood (Make Wood Pickaxe): malformed count expression",
        "skills[1].requirements.wod (Place Table): unknown factor 'wod'",
        "skills[1].consumption.wood (Place Table): consumes 'wood' but does not require it",
        "cycle: 'Collect Stone' needs stone_pickaxe >= 1",
        "goals[0]: goal 'collect_diamond' is unreachable",
    ):
        assert words in out, out


def _broken(tmp_path: Path, edit) -> str:
    data = json.loads(Path(TRUE_CLASSIC).read_text())
    edit(data)
    path = tmp_path / "kb.json"
    path.write_text(json.dumps(data))
    return str(path)


def test_kb_validate_paths_and_one_root_cause_after_a_skill_fails(invoke, tmp_path) -> None:
    """Collect Wood (skills[0]) fails to parse: the paths after it stay the file's, and
    the skills that need wood are one error, not thirty."""

    def break_wood(data):
        data["skills"][0]["gain"]["wood"]["expression"] = "lambda n: n +"

    result = invoke("kb", "validate", _broken(tmp_path, break_wood))
    assert result.exit_code == 1
    out = result.stdout
    assert "skills[0].gain.wood.expression (Collect Wood): malformed" in out
    assert "skills[1].requirements.wood (Place Table): can never run" in out
    assert "did not parse: 'Collect Wood'" in out and "also needed by 'Make Wood Pickaxe'" in out
    assert "6 more skills can never run because of the above: 'Collect Stone'" in out
    assert sum("can never run" in line for line in out.splitlines()) == 2
    assert "; 5 error(s)" in out


def test_kb_validate_refuses_more_skills_than_k_max(invoke) -> None:
    result = invoke("kb", "validate", TRUE_CLASSIC, "--max-skills", "8")
    assert result.exit_code == 1
    assert "22 skills, more than K_max = 8" in result.stdout


def test_kb_validate_finds_eq_targets_that_can_never_fire(invoke, tmp_path) -> None:
    def eq(target):
        def edit(data):
            data["skills"][0]["termination"] = [{"factor": "wood", "op": "eq", "target": target}]

        return edit

    for target, words in (
        ("lambda n: 12", "wood == 12 is outside 0..9"),
        ("lambda n: 2.5", "whole"),
    ):
        result = invoke("kb", "validate", _broken(tmp_path, eq(target)))
        assert (
            result.exit_code == 1 and "can never fire" in result.stdout and words in result.stdout
        )
    result = invoke("kb", "validate", _broken(tmp_path, eq("lambda n: 3")))
    assert result.exit_code == 0, result.stdout


def test_kb_validate_unreadable_file(invoke, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    result = invoke("kb", "validate", str(bad))
    assert (
        result.exit_code == 2
        and result.stderr.startswith("error: ")
        and "not valid JSON" in result.stderr
    )


def test_kb_schema(invoke) -> None:
    result = invoke("kb", "schema", "--skill", "--env", "classic")
    assert result.exit_code == 0
    schema = json.loads(result.stdout)
    assert "wood" in schema["properties"]["gain"]["propertyNames"]["enum"]
    assert json.loads(invoke("kb", "schema").stdout)["title"] == "KnowledgeBase"


def _hostile(tmp_path: Path, kind: str) -> str:
    import os

    path = tmp_path / f"{kind}.json"
    if kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "latin1":
        path.write_bytes('{"env": "classic", "skills": [], "note": "caf\xe9"}'.encode("latin-1"))
    elif kind == "huge_int":
        path.write_text('{"env": "classic", "skills": [], "n": ' + "9" * 100_000 + "}")
    elif kind == "deep":
        path.write_text("[" * 10_000 + "]" * 10_000)
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    elif kind == "duplicate":
        path.write_text('{"env": "classic", "skills": [{"skill_name": "A", "skill_name": "B"}]}')
    elif kind == "big":
        path.write_bytes(b" " * (9 * 1024 * 1024) + b"{}")
    else:
        return "/dev/zero"
    return str(path)


@pytest.mark.parametrize(
    "kind, words",
    [
        ("binary", "not UTF-8"),
        ("latin1", "not UTF-8"),
        ("huge_int", "not valid JSON"),
        ("deep", "nested too deeply"),
        ("fifo", "not a regular file"),
        ("directory", "a directory"),
        ("big", "larger than 8 MB"),
        ("duplicate", "duplicate key(s) 'skill_name'"),
        ("dev_zero", "not a regular file"),
    ],
)
def test_kb_validate_hostile_files_are_one_line(invoke, tmp_path: Path, kind, words) -> None:
    result = invoke("kb", "validate", _hostile(tmp_path, kind))
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], result.stderr
