"""Resource-aware STRIPS planning over skill specs, and skill validation (pure Python, no jax).

Main entry points: :func:`plan` (backward chaining over counts, checked by
:func:`simulate`), :func:`parse_goal`, :func:`validate_skills` (paper 3.1) and
:func:`graph_problems` (cycles and unreachable goals for ``scalar kb validate``).
"""

from scalar.planner.errors import (
    CycleError,
    GoalError,
    InfeasibleGoalError,
    PlanningError,
    SimulationError,
)
from scalar.planner.goals import FactGoal, Goal, SkillGoal, parse_goal
from scalar.planner.operators import Operator, initial_state
from scalar.planner.plan import Plan, PlanStep, plan
from scalar.planner.reach import Reachability, reachability
from scalar.planner.simulate import Simulation, ephemeral_keys, simulate
from scalar.planner.validate import Discarded, SkillValidation, graph_problems, validate_skills

__all__ = [
    "CycleError",
    "Discarded",
    "FactGoal",
    "Goal",
    "GoalError",
    "InfeasibleGoalError",
    "Operator",
    "Plan",
    "PlanStep",
    "PlanningError",
    "Reachability",
    "SimulationError",
    "Simulation",
    "SkillGoal",
    "SkillValidation",
    "ephemeral_keys",
    "graph_problems",
    "initial_state",
    "parse_goal",
    "plan",
    "reachability",
    "simulate",
    "validate_skills",
]
