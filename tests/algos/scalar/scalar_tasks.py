"""Shared pieces of the SCALAR tests: the true-recipe KB and its wood-pickaxe chain."""

from pathlib import Path

from scalar.algos.scalar.chain import PlanArrays
from scalar.skills import load_kb
from scalar.skills.compile import compile_skills, skill_index

TRUE_KB = Path(__file__).parents[2] / "data" / "kb" / "classic_true_recipes.json"


def pickaxe_task(env, max_skills: int, max_plan: int):
    """(table, plan) of Collect Wood(2) -> Make Wood Pickaxe(1) on the true-recipe KB."""
    kb = load_kb(TRUE_KB)
    table = compile_skills(kb.skills, env.registry, max_skills=max_skills)
    ids = skill_index(kb.skills)
    plan = PlanArrays.build([(ids["Collect Wood"], 2), (ids["Make Wood Pickaxe"], 1)], max_plan)
    return table, plan
