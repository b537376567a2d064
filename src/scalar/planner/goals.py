"""Goals: a factor with an amount, or a skill with a count, parsed from short names.

Accepted spellings, tried in this order:

- an env alias: ``unlock_gnomish_ladder`` (Craftax: ``level:monsters_killed_1 >= 8``);
- ``FACTOR>=AMOUNT``, e.g. ``wood>=5`` or ``achievement:COLLECT_DIAMOND>=1``;
- a factor name, e.g. ``iron_pickaxe`` or ``achievement:EAT_PLANT`` (amount 1);
- a lower-case achievement, e.g. ``collect_diamond`` -> ``achievement:COLLECT_DIAMOND``;
- a skill name, optionally with a count: ``Make Stone Pickaxe`` or ``Collect Wood(5)``.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

from scalar.planner.errors import GoalError
from scalar.skills.schema import KnowledgeBase
from scalar.symbolic.registry import FactorRegistry

MONSTERS_TO_OPEN_LADDER = 8
"""craftax/constants.py MONSTERS_KILLED_TO_CLEAR_LEVEL: kills on a floor that open its ladder."""


@dataclass(frozen=True)
class FactGoal:
    """Reach ``factor >= amount``."""

    factor: str
    amount: int = 1

    def __str__(self) -> str:
        return f"{self.factor} >= {self.amount}"


@dataclass(frozen=True)
class SkillGoal:
    """Run ``skill`` with count ``n``: its prerequisites, then the skill itself."""

    skill: str
    n: int = 1

    def __str__(self) -> str:
        return f"{self.skill}({self.n})"


Goal = FactGoal | SkillGoal

GOAL_ALIASES: dict[str, dict[str, FactGoal]] = {
    "craftax": {
        "unlock_gnomish_ladder": FactGoal("level:monsters_killed_1", MONSTERS_TO_OPEN_LADDER),
    },
}

_AT_LEAST = re.compile(r"^\s*([A-Za-z_:0-9]+)\s*>=\s*([0-9]+)\s*$")
_WITH_COUNT = re.compile(r"^(.*?)\s*\(\s*([0-9]+)\s*\)\s*$")


MAX_GOAL_COUNT = 10_000
"""Largest count a goal may ask for (Craftax's counts are single or double digits)."""


def _count(digits: str) -> int:
    if len(digits) > len(str(MAX_GOAL_COUNT)) or int(digits) > MAX_GOAL_COUNT:
        shown = digits if len(digits) <= 12 else digits[:12] + "..."
        raise GoalError(f"goal count {shown} is too large (at most {MAX_GOAL_COUNT:,})")
    return int(digits)


def parse_goal(text: str, kb: KnowledgeBase, registry: FactorRegistry) -> Goal:
    """Turn a goal string into a FactGoal or SkillGoal; GoalError with suggestions if none fits."""
    text = text.strip()
    alias = GOAL_ALIASES.get(registry.env_name, {}).get(text)
    if alias is not None:
        return alias
    if (match := _AT_LEAST.match(text)) is not None:
        factor, amount = match.group(1), _count(match.group(2))
        if factor not in registry:
            try:
                registry[factor]
            except KeyError as error:  # UnknownFactorError, with a suggestion
                raise GoalError(str(error)) from None
        return FactGoal(factor, amount)
    if text in registry:
        return FactGoal(text, 1)
    achievement = f"achievement:{text.upper()}"
    if text == text.lower() and achievement in registry:
        return FactGoal(achievement, 1)
    return _skill_goal(text, kb, registry)


def _skill_goal(text: str, kb: KnowledgeBase, registry: FactorRegistry) -> SkillGoal:
    name, n = text, 1
    if (match := _WITH_COUNT.match(text)) is not None:
        name, n = match.group(1), _count(match.group(2))
    by_lower = {s.skill_name.lower(): s.skill_name for s in kb.skills}
    if name.lower() in by_lower:
        return SkillGoal(by_lower[name.lower()], max(n, 1))
    known = [a.lower() for a in registry.achievements] + list(by_lower) + list(registry.names)
    known += list(GOAL_ALIASES.get(registry.env_name, {}))
    close = difflib.get_close_matches(text.lower(), known, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    raise GoalError(f"unknown goal {text!r} for env {registry.env_name!r}{hint}")
