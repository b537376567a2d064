"""Trajectory analysis holds counts steady on a deep chain (issue 13, item 0).

The probe run toward make_iron_pickaxe revised Collect Stone's wood five times (2, none,
2, none, 1), each from successes that happened to place a table. These tests replay
that pattern with recorded executions and a trajectory analysis that saves versions in
a real run directory, as training does.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from scalar.algos.scalar.review import AnalysisConfig, TrajectoryAnalysis, replace_skill
from scalar.analysis.revision import Evidence, Revision
from scalar.analysis.symbolic_analyst import SymbolicAnalyst
from scalar.analysis.trajectory import Change, Execution
from scalar.experiments.rundir import RunDir
from scalar.skills import load_bundled_kb
from scalar.skills.expressions import parse_count_expr
from scalar.symbolic.registry import get_registry

REGISTRY = get_registry("classic")
KB = load_bundled_kb("classic")
MINE = Change(6, "DO", {"stone": 1, "achievement:COLLECT_STONE": 1})


def stone_run(*changes: Change) -> Execution:
    z = {"wood": 3.0, "wood_pickaxe": 1.0}
    end = dict(z)
    for change in changes:
        for key, delta in change.deltas.items():
            end[key] = end.get(key, 0.0) + delta
    return Execution("Collect Stone", 1, "success", z, end, changes, {"DO": 1}, 10)


def evidence(*executions: Execution) -> Evidence:
    return Evidence("success", "Collect Stone", 1, executions)


def analysis(tmp_path, analyst, **cfg) -> TrajectoryAnalysis:
    learner = SimpleNamespace(
        scalar=SimpleNamespace(max_plan=16, max_skills=32),
        network_config=SimpleNamespace(max_active=16),
    )
    run = RunDir.create(tmp_path / "run", {})
    return TrajectoryAnalysis(
        learner, analyst, REGISTRY, AnalysisConfig(**cfg), run, "make_stone_pickaxe"
    )


def with_wood(spec, amount: int | None):
    req, cons = dict(spec.requirements), dict(spec.consumption)
    if amount is None:
        req.pop("wood", None)
        cons.pop("wood", None)
    else:
        req["wood"] = cons["wood"] = parse_count_expr(f"lambda n: {amount}")
    return spec.model_copy(update={"requirements": req, "consumption": cons})


class Scripted:
    """Proposes the next wood count of a script on each review (an analyst that flips)."""

    name = "scripted"

    def __init__(self, *woods: int | None):
        self.woods = list(woods)
        self.calls = 0

    def review(self, spec, kb, evidence):
        amount = self.woods[min(self.calls, len(self.woods) - 1)]
        self.calls += 1
        return Revision(with_wood(spec, amount), self.name, (f"wood -> {amount}",))


def test_recorded_table_placements_neither_add_wood_nor_oscillate(tmp_path):
    """Successes with and without an incidental table: no revision in either order."""
    ta = analysis(tmp_path, SymbolicAnalyst(REGISTRY))
    kb = KB
    table = Change(2, "PLACE_TABLE", {"wood": -2, "achievement:PLACE_TABLE": 1})
    recordings = [
        evidence(stone_run(table, MINE), stone_run(table, MINE)),
        evidence(stone_run(MINE), stone_run(MINE)),
        evidence(stone_run(Change(2, "PLACE_TABLE", {"wood": -1}), MINE), stone_run(MINE)),
    ]
    for ev in recordings:
        assert ta._review(kb.skill("Collect Stone"), kb, ev) is None
    assert not (ta.run.path / "specs").exists()


def test_an_undo_needs_a_second_recording_that_agrees(tmp_path):
    ta = analysis(tmp_path, Scripted(2, None, 2))
    kb = KB
    first = ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)))
    assert first is not None and "wood" in first.spec.consumption
    kb = replace_skill(kb, first.spec)
    # the next review would drop the wood again; the second recording proposes 2: kept
    seconds = []

    def again():
        seconds.append(1)
        return evidence(stone_run(MINE))

    assert ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)), again) is None
    assert seconds == [1]
    lines = (ta.run.path / "analysis.jsonl").read_text().splitlines()
    assert "second recording that agrees" in lines[-1]
    # with no way to record again, an undo is refused as well
    ta.analyst = Scripted(None)
    assert ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE))) is None


def test_a_confirmed_undo_stands_and_then_the_count_stops_changing(tmp_path):
    ta = analysis(tmp_path, Scripted(2, None, None, 1))
    kb = KB
    spec = kb.skill("Collect Stone")
    first = ta._review(spec, kb, evidence(stone_run(MINE)))
    kb = replace_skill(kb, first.spec)
    undo = ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)), lambda: None)
    assert undo is not None and "wood" not in undo.spec.consumption  # both reviews agreed
    kb = replace_skill(kb, undo.spec)
    # two changes already: the third (to 1) is refused, whatever the evidence
    assert ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE))) is None
    assert "changed 2 times already" in (ta.run.path / "analysis.jsonl").read_text()
    versions = sorted(p.name for p in (ta.run.path / "specs").iterdir())
    assert versions == ["collect_stone.v1.json", "collect_stone.v2.json"]


def test_the_count_history_is_read_back_from_the_run_after_a_resume(tmp_path):
    ta = analysis(tmp_path, Scripted(2))
    kb = KB
    first = ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)))
    kb = replace_skill(kb, first.spec)
    ta.run.release()
    resumed = TrajectoryAnalysis(
        ta.learner, Scripted(None), REGISTRY, AnalysisConfig(), RunDir.open(ta.run.path), ta.goal
    )
    assert resumed.held_values("Collect Stone", "wood", kb.skill("Collect Stone")) == [
        (None, None),
        ("lambda n: 2", "lambda n: 2"),
    ]
    assert resumed._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE))) is None


@pytest.mark.parametrize("confirm", [True, False])
def test_other_counts_of_a_held_revision_still_change(tmp_path, confirm):
    """Holding one oscillating count back keeps the revision's other changes."""
    ta = analysis(tmp_path, Scripted(2), confirm_undo=confirm)
    kb = KB
    first = ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)))
    kb = replace_skill(kb, first.spec)

    class Both:
        name = "both"

        def review(self, spec, kb, evidence):
            revised = with_wood(spec, None)
            req = {**revised.requirements, "sapling": parse_count_expr("lambda n: 1")}
            cons = {**revised.consumption, "sapling": parse_count_expr("lambda n: 1")}
            return Revision(
                revised.model_copy(update={"requirements": req, "consumption": cons}), "both"
            )

    ta.analyst = Both()
    revision = ta._review(kb.skill("Collect Stone"), kb, evidence(stone_run(MINE)))
    assert str(revision.spec.consumption["sapling"]) == "lambda n: 1"
    if confirm:
        assert str(revision.spec.consumption["wood"]) == "lambda n: 2"  # the undo is held
        assert any("second recording" in r for r in revision.reasons)
    else:
        assert "wood" not in revision.spec.consumption


def test_the_recording_window_is_sized_by_the_chains_episodes(tmp_path):
    """Item 4: not a fixed 4 x 256 steps; Eat Plant's ~600-step wait fits."""
    from scalar.algos.scalar.curriculum import SkillProgress

    ta = analysis(tmp_path, Scripted(None), record_steps=256, max_rounds=4)
    assert ta.rounds == 4  # length not known yet: the fixed fallback
    tracker = SkillProgress()
    for ended in (2.0, 0.0, 2.0):  # 3 updates of 8 envs x 300 steps, 4 episodes
        tracker.add(
            {"target_successes": 0.0, "target_attempts": 0.0, "frames": 2400.0, "episodes": ended}
        )
    assert tracker.episode_length == 1800.0
    ta.episode_length = tracker.episode_length
    assert ta.rounds == 15  # 2 x 1800 steps, in rounds of 256
    ta.episode_length = 100.0
    assert ta.rounds == 1
    ta.episode_length = 1e6
    assert ta.rounds == 16  # bounded by max_record_steps (4096)


def test_an_agent_alive_at_the_chains_episode_length_has_not_failed_yet(tmp_path):
    """An execution still running when the recording ends is a failure ("unfinished")
    only after the chain's mean episode length (Eat Plant: alive after 128 steps of a
    600-step wait read as a timeout), never less than half a round, and within half
    the window so that one can be seen."""
    ta = analysis(tmp_path, Scripted(None), record_steps=256, max_rounds=4)
    assert ta.unfinished_after == 128  # length not known yet
    ta.episode_length = 250.4
    assert (ta.rounds, ta.unfinished_after) == (2, 251)
    ta.episode_length = 60.0
    assert (ta.rounds, ta.unfinished_after) == (1, 128)
    ta.episode_length = 1e6
    assert (ta.rounds, ta.unfinished_after) == (16, 2048)


def test_a_folded_table_is_reviewed_from_the_skill_that_placed_it(tmp_path, monkeypatch):
    """Ephemeral substitution: no Place Table step is ever recorded, yet its count is
    corrected (table_3_wood) from the table each Make Wood Pickaxe success placed, and
    the pickaxe keeps its own count of 1."""
    from pathlib import Path

    from scalar.planner import plan
    from scalar.skills import load_kb

    kb = load_kb(Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json")
    steps = plan(kb, "make_wood_pickaxe", merge_ephemeral=True).steps
    assert steps[-1].absorbed == (("Place Table", 1),)
    changes = (
        Change(0, "DO", {"wood": 1}),  # the 4th wood the KB did not plan for
        Change(3, "PLACE_TABLE", {"wood": -3, "achievement:PLACE_TABLE": 1}),
        Change(5, "MAKE_WOOD_PICKAXE", {"wood": -1, "wood_pickaxe": 1}),
    )
    win = Execution("Make Wood Pickaxe", 1, "success", {"wood": 3.0}, {"wood": 0.0}, changes, {}, 6)
    ta = analysis(tmp_path, SymbolicAnalyst(REGISTRY))
    ta.merge_ephemeral, ta.goal = True, "make_wood_pickaxe"
    monkeypatch.setattr(ta, "record", lambda state, steps, success, salt=0: {0: [], 1: [win] * 3})
    context = {"success_rate": 0.1, "frames": 1000}
    outcome = ta.on_success(SimpleNamespace(), kb, steps, set(), context)
    assert outcome.target is None  # Make Wood Pickaxe used 1 wood of its own, as specified
    [table] = outcome.prerequisites
    assert table.spec.skill_name == "Place Table"
    assert str(table.spec.consumption["wood"]) == "lambda n: 3"
    # the run replans with the corrected table: 4 wood collected before the pickaxe
    replanned = plan(outcome.kb, "make_wood_pickaxe", merge_ephemeral=True)
    assert replanned.steps[0].skill == "Collect Wood" and replanned.steps[0].n == 4
    version = (ta.run.path / "specs" / "place_table.v1.json").read_text()
    assert '"trained": true' in version
