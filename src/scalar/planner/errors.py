"""Errors the planner raises; each message names the factor or skills at fault."""

from __future__ import annotations


class PlanningError(ValueError):
    """No valid plan exists (or the search gave up); the message says why."""


class InfeasibleGoalError(PlanningError):
    """A needed fact is unreachable; ``missing`` names the factors no skill can provide."""

    def __init__(self, message: str, missing: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.missing = missing


class CycleError(InfeasibleGoalError):
    """A needed fact is unreachable because skills need each other's gains."""

    def __init__(self, message: str, cycle: tuple[str, ...]) -> None:
        super().__init__(message)
        self.cycle = cycle


class SimulationError(PlanningError):
    """Symbolically running a plan broke a requirement, the cap, or non-negativity."""


class GoalError(ValueError):
    """A goal string that names no factor, achievement or skill."""
