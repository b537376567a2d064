"""Holding trajectory analysis steady across a run (issue 13, item 0).

A probe run toward make_iron_pickaxe revised Collect Stone's wood five times (2, none,
2, none, 1), restarting the skill each time. :class:`CountHistory` keeps, per skill, the
counts it has held in this run (read back from RUN_DIR/specs after a resume) and takes
out of a revision the count changes that would oscillate: a change that sets a count
back to a value it held before stands only if a second recording agrees, and one count
of one skill changes at most ``max_count_changes`` times.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from scalar.analysis.revision import Analyst, Evidence, Revision, spec_diff
from scalar.skills.schema import KnowledgeBase, SkillSpec


class CountHistory:
    """The (requirement, consumption) counts each skill has held in one run."""

    def __init__(self, specs_dir: Path, max_count_changes: int, confirm_undo: bool):
        self.specs_dir = specs_dir
        self.max_count_changes, self.confirm_undo = max_count_changes, confirm_undo
        self._held: dict[str, list[dict]] | None = None
        """Per skill, the spec (json) it held before each saved revision, oldest first;
        read from ``specs_dir`` on first use."""

    def _load(self) -> dict[str, list[dict]]:
        if self._held is None:
            records = []
            folder = self.specs_dir
            for path in folder.glob("*.v*.json") if folder.is_dir() else ():
                try:
                    record = json.loads(path.read_text())
                    records.append((int(record["version"]), record["skill"], record["before"]))
                except (OSError, ValueError, KeyError, TypeError):
                    continue  # a damaged version file: its history is not counted
            self._held = {}
            for _, name, before in sorted(records, key=lambda r: r[0]):
                self._held.setdefault(name, []).append(before)
        return self._held

    def saved(self, old: SkillSpec) -> None:
        """A revision of ``old`` was saved: ``old``'s counts join its history."""
        if self._held is not None:
            self._held.setdefault(old.skill_name, []).append(old.model_dump(mode="json"))

    def held_values(self, skill: str, key: str, current: SkillSpec) -> list[tuple]:
        """The (requirement, consumption) of ``key`` that ``skill`` has held in this run,
        oldest first, ending with the current one (consecutive repeats merged)."""
        values = [count_of(s, key) for s in self._load().get(skill, [])]
        values.append(count_of(current.model_dump(mode="json"), key))
        return [v for i, v in enumerate(values) if i == 0 or v != values[i - 1]]

    def steady(
        self,
        spec: SkillSpec,
        kb: KnowledgeBase,
        revision: Revision,
        analyst: Analyst,
        again: Callable[[], Evidence] | None,
    ) -> tuple[Revision | None, list[str]]:
        """``revision`` without the count changes that would oscillate, and the reasons
        for what was held back; (None, reasons) when nothing of it is left. An undo
        stands only if ``analyst`` reviewing a second recording (``again``) agrees."""
        new = revision.spec.model_dump(mode="json")
        old = spec.model_dump(mode="json")
        keys = {
            k
            for f in ("requirements", "consumption")
            for k in spec_diff(spec, revision.spec).get(f, {})
        }
        held: list[str] = []
        second: Revision | None | bool = False  # False: not recorded yet
        for key in sorted(keys):
            values = self.held_values(spec.skill_name, key, spec)
            proposed = count_of(new, key)
            if len(values) - 1 >= self.max_count_changes:
                held.append(
                    f"kept {key!r}: it changed {len(values) - 1} times already "
                    f"(AnalysisConfig.max_count_changes {self.max_count_changes})"
                )
            elif self.confirm_undo and proposed in values[:-1]:
                if second is False:
                    second = analyst.review(spec, kb, again()) if again else None
                confirmed = second is not None and (
                    count_of(second.spec.model_dump(mode="json"), key) == proposed
                )
                if confirmed:
                    continue
                held.append(
                    f"kept {key!r}: undoing an earlier revision needs a second recording that agrees"
                )
            else:
                continue
            for field in ("requirements", "consumption"):
                if key in old[field]:
                    new[field][key] = old[field][key]
                else:
                    new[field].pop(key, None)
        if not held:
            return revision, held
        steady = SkillSpec.model_validate(new)
        if steady == spec:
            return None, held
        return Revision(steady, revision.analyst, revision.reasons, revision.details), held


def count_of(spec: dict, key: str) -> tuple:
    """(requirement, consumption) of ``key`` in a spec's json, None where absent."""
    return (spec.get("requirements", {}).get(key), spec.get("consumption", {}).get(key))
