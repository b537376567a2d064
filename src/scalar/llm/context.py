"""Prompt sections built from an env's factor registry, never from hard-coded lists.

The paper's prompts list the symbolic state space (inventory items, achievements,
intrinsics, and for Craftax floors). We render those lists from
:func:`scalar.symbolic.registry.get_registry`, so a prompt can only ever name factors
the skill compiler accepts. Pure Python: no jax.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

from scalar.skills.schema import SkillSpec
from scalar.symbolic.registry import UNSEEN_DISTANCE, Factor, FactorRegistry

ENV_TITLES = {"classic": "Craftax-Classic", "craftax": "Craftax"}

TIER_MEANINGS = {
    "pickaxe": "0 none, 1 wood, 2 stone, 3 iron, 4 diamond",
    "sword": "0 none, 1 wood, 2 stone, 3 iron, 4 diamond",
    "armour_helmet": "0 none, 1 iron, 2 diamond",
    "armour_chestplate": "0 none, 1 iron, 2 diamond",
    "armour_leggings": "0 none, 1 iron, 2 diamond",
    "armour_boots": "0 none, 1 iron, 2 diamond",
}
"""What the values of Craftax's tiered items mean (the registry knows only their caps)."""

_KIND_TITLES = {
    "inventory": "Inventory items",
    "achievement": "Achievements",
    "intrinsic": "Status values",
    "level": "Floors and kills",
    "attribute": "Attributes",
}


def env_title(registry: FactorRegistry) -> str:
    return ENV_TITLES.get(registry.env_name, registry.env_name)


def _inventory_line(factor: Factor) -> str:
    if factor.binary:
        return f"{factor.name} (held or not: 0 or 1)"
    if factor.name in TIER_MEANINGS:
        return f"{factor.name} (a tier: {TIER_MEANINGS[factor.name]})"
    if factor.cap is not None:
        return f"{factor.name} (a count, at most {factor.cap})"
    return f"{factor.name} (a count)"


def _level_line(factor: Factor) -> str:
    if factor.name == "level:player_level":
        top = f", deepest {factor.cap}" if factor.cap is not None else ""
        return f"{factor.name} (the floor the agent is on: 0 is the overworld{top})"
    if factor.name.startswith("level:monsters_killed_"):
        floor = factor.name.rsplit("_", 1)[-1]
        return f"{factor.name} (monsters killed on floor {floor})"
    return factor.name


def _kind_lines(registry: FactorRegistry, kind: str) -> list[str]:
    factors = registry.of_kind(kind)
    if kind == "inventory":
        return [_inventory_line(f) for f in factors]
    if kind == "level":
        return [_level_line(f) for f in factors]
    if kind == "achievement":  # one line: they are many and self-explanatory
        return [", ".join(f.name for f in factors)]
    return [f"{f.name} (0 to {f.cap})" if f.cap is not None else f.name for f in factors]


def state_space_text(registry: FactorRegistry) -> str:
    """The factors a skill may gain or require, grouped by kind (the ``type`` of a gain)."""
    sections = []
    for kind, title in _KIND_TITLES.items():
        if not registry.of_kind(kind):
            continue
        lines = "\n".join(f"- {line}" for line in _kind_lines(registry, kind))
        sections.append(f'**{title}** (type "{kind}"):\n{lines}')
    return "\n\n".join(sections)


def distance_text(registry: FactorRegistry) -> str:
    """The ``closest:`` factors, usable in termination and reward only."""
    names = ", ".join(f.name for f in registry.of_kind("closest"))
    return (
        f'**Distances** (type "closest"): {names}.\n'
        f"Each is the number of cells (L1) to the nearest block of that type in view, "
        f"{UNSEEN_DISTANCE} when none is in view; it shrinks as the agent approaches."
    )


def amount_rules(registry: FactorRegistry) -> str:
    """How tools and tiers are counted in this env (the paper's note on binary tools)."""
    binary = [f.name for f in registry.of_kind("inventory") if f.binary]
    tiers = [f.name for f in registry.of_kind("inventory") if f.name in TIER_MEANINGS]
    lines = []
    if binary:
        lines.append(f"- These items are held or not (0 or 1), never more: {', '.join(binary)}.")
    if tiers:
        lines.append(
            "- These items are tiers, not counts; require the tier the skill needs "
            f"(e.g. 2 for stone): {', '.join(tiers)}."
        )
    lines.append("- Tools and stations are durable: required, never consumed.")
    return "\n".join(lines)


def phase1_env_notes(registry: FactorRegistry) -> dict[str, str]:
    """Phase 1 lines that exist only for envs with floors: ``extra_fields``, ``scope_note``."""
    if "level:player_level" not in registry:
        return {"extra_fields": "", "scope_note": ""}
    return {
        "extra_fields": "- `floor_availability`: the floors (numbers, 0 = overworld) the skill "
        "can be done on, `[]` when only the overworld;\n",
        "scope_note": " Include going down to each floor the guide covers.",
    }


def skill_summary(spec: SkillSpec, *, with_counts: bool = True, with_code: bool = False) -> dict:
    """A skill as prompt JSON: name, description, gain (+ counts) (+ termination/reward)."""
    exclude = set() if with_code else {"termination", "reward"}
    if not with_counts:
        exclude |= {"requirements", "consumption", "ephemeral"}
    return spec.model_dump(mode="json", exclude=exclude, exclude_none=True)


def skills_json(specs: Iterable[SkillSpec], **options: bool) -> str:
    return json.dumps([skill_summary(s, **options) for s in specs], indent=2)
