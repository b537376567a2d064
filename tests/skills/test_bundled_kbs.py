"""The bundled tutorials and hand-written KBs: coverage, labels, and the deliberate prior errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from scalar.skills import load_bundled_kb, load_kb, tutorial_text
from scalar.symbolic.registry import get_registry

TRUE_KB = Path(__file__).resolve().parents[1] / "data" / "kb"


@pytest.mark.parametrize("env", ["classic", "craftax"])
def test_tutorial_exists_and_is_referenced(env: str) -> None:
    kb = load_bundled_kb(env)
    text = tutorial_text(kb.tutorial)
    assert text == tutorial_text(env)
    assert len(text.split()) > 400
    assert "crafting table" in text.lower()


@pytest.mark.parametrize("env", ["classic", "craftax"])
def test_bundled_kb_is_labelled_hand_written(env: str) -> None:
    kb = load_bundled_kb(env)
    assert kb.provenance.startswith("HAND-WRITTEN")
    assert "NOT the game's true recipes" in kb.provenance


def test_classic_kb_covers_every_achievement() -> None:
    kb = load_bundled_kb("classic")
    gained = {key for skill in kb.skills for key in skill.gain}
    achievements = {f"achievement:{a}" for a in get_registry("classic").achievements}
    assert len(achievements) == 22
    assert achievements <= gained


def test_craftax_kb_covers_overworld_dungeon_and_mines() -> None:
    kb = load_bundled_kb("craftax")
    gained = {key for skill in kb.skills for key in skill.gain}
    needed = {
        "wood",
        "stone",
        "coal",
        "iron",
        "diamond",
        "pickaxe",
        "sword",
        "arrows",
        "torches",
        "bow",
        "achievement:PLACE_TABLE",
        "achievement:PLACE_FURNACE",
        "achievement:ENTER_DUNGEON",
        "achievement:FIND_BOW",
        "level:monsters_killed_1",
        "achievement:ENTER_GNOMISH_MINES",
        "level:player_level",
    }
    assert needed <= gained
    ladder = kb.skill("Enter Gnomish Mines")
    assert ladder.requirements["level:monsters_killed_1"](1) == 8


def _req(kb, skill: str, key: str) -> int:
    expr = kb.skill(skill).requirements.get(key)
    return expr.ceil(1) if expr is not None else 0


def test_bundled_classic_kb_overestimates_like_an_llm_prior() -> None:
    bundled = load_bundled_kb("classic")
    true = load_kb(TRUE_KB / "classic_true_recipes.json")
    assert (
        _req(bundled, "Make Iron Pickaxe", "iron")
        == 3
        > _req(true, "Make Iron Pickaxe", "iron")
        == 1
    )
    assert _req(bundled, "Place Table", "wood") > _req(true, "Place Table", "wood")
    assert _req(bundled, "Place Furnace", "stone") > _req(true, "Place Furnace", "stone")
    # Only overestimates: the bundled KB never asks for less than the game needs.
    for spec in true.skills:
        for key, expr in spec.requirements.items():
            assert _req(bundled, spec.skill_name, key) >= expr.ceil(1), (spec.skill_name, key)
