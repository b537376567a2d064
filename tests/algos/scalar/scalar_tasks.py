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


FRAMES_PER_UPDATE = 8 * 16
"""Frames of one update at the smoke preset (8 envs x 16 steps)."""


def place_table_run(updates_per_skill: int, max_plan: int = 16, **fields):
    """A TrainRunConfig of ``scalar train --preset smoke`` toward place_table on the
    true-recipe KB (Collect Wood(2) -> Place Table), analysis off unless ``fields`` say
    otherwise. At the CLI's sizes, its programs are shared with the CLI tests'."""
    from scalar.algos.scalar.learner import ScalarConfig
    from scalar.algos.scalar.review import AnalysisConfig
    from scalar.algos.scalar.run_config import TrainRunConfig
    from scalar.envs.craftax import EnvConfig
    from scalar.rl.config import PPO_SMOKE

    return TrainRunConfig(
        EnvConfig("classic"),
        fields.pop("ppo", None) or PPO_SMOKE,
        ScalarConfig(max_plan=max_plan),
        goal=fields.pop("goal", "place_table"),
        kb_path=str(TRUE_KB),
        frames_per_skill=FRAMES_PER_UPDATE * updates_per_skill,
        **{"analysis": AnalysisConfig(enabled=False), **fields},
    )


def configs_of_train(tmp_path: Path, *flag_sets: list[str]) -> list[tuple[dict, object]]:
    """``scalar train --goal place_table --preset smoke`` with each of ``flag_sets``,
    stopped before training: (config.json as written, the TrainRunConfig) per set."""
    import json

    import pytest
    from typer.testing import CliRunner

    import scalar.cli.main as main_mod

    runs, out = [], []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(main_mod, "_run_curriculum", lambda cfg, run: runs.append(cfg))
        for i, flags in enumerate(flag_sets):
            where = tmp_path / f"out{i}"
            args = ["train", "--goal", "place_table", "--preset", "smoke", "--out", str(where)]
            result = CliRunner().invoke(main_mod.app, [*args, *flags])
            assert result.exit_code == 0, result.output
            out.append(json.loads((where / "config.json").read_text()))
    return list(zip(out, runs, strict=True))
