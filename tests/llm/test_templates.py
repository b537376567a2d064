"""Prompt templates: shipped, versioned, filled strictly, state space from the registry."""

from __future__ import annotations

import pytest

from scalar.llm import context
from scalar.llm.templates import TemplateError, available, load_template, parse_template
from scalar.symbolic.registry import get_registry

EXPECTED = {
    "phase1_extract",
    "phase2_requirements",
    "phase2_floors_craftax",
    "phase2_requirements_craftax",
    "phase3_reward",
    "analysis_success",
    "analysis_failure",
}


def test_every_template_ships_with_a_version() -> None:
    shipped = available()
    assert set(shipped) >= EXPECTED
    for name in EXPECTED:
        template = load_template(name)
        assert template.id == f"{name}.v{shipped[name][-1]}"
        assert template.placeholders, name
        assert "<!-- template:" not in template.body  # the header is not sent to the model


def test_fill_replaces_placeholders_and_keeps_json_braces() -> None:
    template = load_template("phase2_floors_craftax", 1)
    text = template.fill(skill='{"skill_name": "Enter Dungeon"}', tutorial="Floors go down.")
    assert '{"skill_name": "Enter Dungeon"}' in text and "Floors go down." in text
    assert "{{" not in text
    reward = load_template("phase3_reward").fill(
        env_title="Craftax-Classic",
        state_space="S",
        distances="D",
        skill="{}",
        max_conditions=4,
        max_coefficient=0.01,
        health_penalty=0.1,
    )
    assert '{"factor": "wood", "op": "ge", "target": "lambda n: n"}' in reward


def test_missing_and_unused_values_are_errors() -> None:
    template = load_template("phase2_floors_craftax")
    with pytest.raises(TemplateError, match=r"missing value\(s\) for \{\{tutorial\}\}"):
        template.fill(skill="{}")
    with pytest.raises(TemplateError, match="does not use: extra"):
        template.fill(skill="{}", tutorial="t", extra="x")


def test_filled_text_is_not_expanded_again() -> None:
    template = parse_template("<!-- template: demo v3 -->\nA {{a}} B {{ b }}\n", "demo", 3)
    assert template.id == "demo.v3"
    assert template.fill(a="{{b}}", b="{x}") == "A {{b}} B {x}\n"


def test_header_must_match_the_file_name() -> None:
    with pytest.raises(TemplateError, match="header says other v1"):
        parse_template("<!-- template: other v1 -->\nbody\n", "demo", 1)
    with pytest.raises(TemplateError, match="first line must be"):
        parse_template("no header\n", "demo", 1)


def test_unknown_name_or_version() -> None:
    with pytest.raises(TemplateError, match="no prompt template named 'nope'"):
        load_template("nope")
    with pytest.raises(TemplateError, match="has no version 99"):
        load_template("phase1_extract", 99)


@pytest.mark.parametrize("env", ["classic", "craftax"])
def test_state_space_lists_every_countable_factor_of_the_registry(env: str) -> None:
    registry = get_registry(env)
    text = context.state_space_text(registry)
    for factor in registry.factors:
        if factor.kind != "closest":
            assert factor.name in text, factor.name
    assert "closest:" not in text
    distances = context.distance_text(registry)
    assert all(f.name in distances for f in registry.of_kind("closest"))
    if env == "craftax":
        assert "level:player_level" in text and "pickaxe (a tier" in text
    else:
        assert "wood_pickaxe (held or not" in text and "level:" not in text
