"""Which task the curriculum trains next, the routing bound its plans compile to, and
how the skill in training is doing: the planning side of the curriculum loop
(:mod:`scalar.algos.scalar.curriculum`), kept apart from the loop itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from scalar.algos.scalar.learner import ScalarConfig
from scalar.planner import plan as make_plan
from scalar.skills import KnowledgeBase


@dataclass
class SkillProgress:
    """Running success statistics of the skill in training."""

    window: int = 8
    min_attempts: int = 32
    """Attempts in the window before its rate counts toward ``peak``."""
    successes: list[float] = field(default_factory=list)
    attempts: list[float] = field(default_factory=list)
    frames: list[float] = field(default_factory=list)
    episodes: list[float] = field(default_factory=list)
    peak: float = 0.0
    """The best windowed rate since ``new_segment`` (of windows with ``min_attempts``):
    a goal that reached the failure threshold in its last segment is learning, even if
    its noisy window sits below it at the review."""
    segment_successes: float = 0.0
    segment_attempts: float = 0.0
    previous_rate: float = 0.0
    """The success rate of the segment before this one (0 in an attempt's first)."""

    def add(self, metrics: dict) -> None:
        self.successes = (self.successes + [float(metrics["target_successes"])])[-self.window :]
        self.attempts = (self.attempts + [float(metrics["target_attempts"])])[-self.window :]
        self.frames = (self.frames + [float(metrics["frames"])])[-self.window :]
        self.episodes = (self.episodes + [float(metrics["episodes"])])[-self.window :]
        self.segment_successes += float(metrics["target_successes"])
        self.segment_attempts += float(metrics["target_attempts"])
        if self.count >= self.min_attempts:
            self.peak = max(self.peak, self.rate)

    @property
    def segment_rate(self) -> float:
        """Successes per attempt since ``new_segment``."""
        return self.segment_successes / self.segment_attempts if self.segment_attempts else 0.0

    @property
    def rising(self) -> bool:
        """The segment's success rate is above the segment's before: a goal that has
        begun to succeed, even far below the failure threshold, is learning, and a
        failure review that revises it would restart what is learning. On
        runs/eat-plant-m12d the goal's expert reached 0.8% training success (1.2% of
        fresh episodes, 532 steps long) in its first segment after the energy shaping;
        the review at the segment's end added a stone sword and restarted it, and the
        next expert, from scratch on the longer plan, took 3M frames to succeed again."""
        return self.segment_rate > self.previous_rate

    def new_segment(self) -> None:
        self.peak = 0.0
        self.previous_rate = self.segment_rate
        self.segment_successes = self.segment_attempts = 0.0

    @property
    def episode_length(self) -> float | None:
        """Mean env steps per chain episode over the window (None before any ended)."""
        ended = sum(self.episodes)
        return sum(self.frames) / ended if ended else None

    @property
    def count(self) -> float:
        return sum(self.attempts)

    @property
    def rate(self) -> float:
        return sum(self.successes) / self.count if self.count else 0.0


def routing_bound(
    scalar: ScalarConfig, kb: KnowledgeBase, goal: str, merge: bool = False
) -> ScalarConfig:
    """ScalarConfig with max_active = distinct skills of the goal plan (+2 for refinements).

    Every curriculum plan is a prefix of the goal plan, so this bounds the experts in
    a batch; a tighter bound means less routing padding.
    """
    if scalar.max_active is not None:
        return scalar
    distinct = len({s.skill for s in make_plan(kb, goal, merge_ephemeral=merge).steps})
    return replace(scalar, max_active=min(scalar.max_plan, distinct + 2))


def next_task(kb: KnowledgeBase, goal: str, trained: set[str], max_plan: int, merge: bool = False):
    """(target step index, plan steps) for the first untrained skill toward ``goal``
    (``merge``: with ephemeral substitution, whose folded skills need no training)."""
    full = make_plan(kb, goal, merge_ephemeral=merge)
    for i, step in enumerate(full.steps):
        if step.skill not in trained:
            prefix = full.steps[: i + 1]
            if len(prefix) > max_plan:
                raise ValueError(f"plan to {step.skill!r} has {len(prefix)} steps > max_plan")
            return i, prefix, i == len(full.steps) - 1
    return None, full.steps, True
