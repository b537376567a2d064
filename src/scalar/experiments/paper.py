"""The paper's experiments as data: which runs each table or figure needs, at a scale.

An :class:`Experiment` turns (env, scale, goal, KB) into :class:`Cell` s. A cell is
one configuration (possibly several seeds): the ``scalar`` command line that creates
its run directory, and labels that place it in the experiment's table. The runner
(:mod:`scalar.experiments.runner`) creates, resumes or skips each cell, evaluates it
and collects ``results.json``; :mod:`scalar.experiments.tables` and
:mod:`scalar.experiments.figures` read that.

Scales:

- ``smoke``: the ``smoke`` preset (tiny networks), a few updates; the whole experiment
  runs in minutes on a 2-core CPU (the test suite runs every experiment at this scale);
- ``cpu``: the ``cpu`` preset, 1M frames per skill: an experiment in a laptop hour or
  a few (``main`` is the longest);
- ``paper``: the paper's budgets: ``paper`` preset, 1e8 frames per skill within 1e9,
  baselines at 1e9, 5 seeds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class Scale:
    name: str
    sizes: tuple[str, ...]
    """Preset and size flags for ``scalar train`` and ``scalar baseline``."""
    frames_per_skill: int
    total_frames: int | None
    baseline_frames: int
    eval_episodes: int
    eval_max_steps: int | None
    seeds: int
    eval_every: int | None
    """0: no curves; None: the commands' defaults."""


SCALES: dict[str, Scale] = {
    "smoke": Scale(
        "smoke",
        ("--preset", "smoke"),
        frames_per_skill=256,
        total_frames=None,
        baseline_frames=512,
        eval_episodes=4,
        eval_max_steps=64,
        seeds=1,
        eval_every=0,
    ),
    "cpu": Scale(
        "cpu",
        ("--preset", "cpu"),
        frames_per_skill=1_000_000,
        total_frames=None,
        baseline_frames=2_000_000,
        eval_episodes=256,
        eval_max_steps=None,
        seeds=3,
        eval_every=None,
    ),
    "paper": Scale(
        "paper",
        ("--preset", "paper"),
        frames_per_skill=100_000_000,
        total_frames=1_000_000_000,
        baseline_frames=1_000_000_000,
        eval_episodes=256,
        eval_max_steps=None,
        seeds=5,
        eval_every=None,
    ),
}


@dataclass(frozen=True)
class Cell:
    """One configuration of an experiment, run for the experiment's seeds."""

    key: str
    """Its directory under ``EXP_DIR/runs/`` (``table_3_wood/scalar``)."""
    labels: dict[str, str]
    """Where it sits in the table: e.g. {"row": "table_3_wood", "column": "SCALAR"}."""
    argv: tuple[str, ...]
    """``scalar`` arguments that create it, without ``--out`` and ``--seeds``."""
    kind: str = "scalar"
    """scalar or baseline: which rates its eval.json holds."""
    frames_like: str | None = None
    """A baseline at equal frames: its ``--frames`` is the mean frames of this cell."""
    eval_argv: tuple[str, ...] = ()
    cpus: float = 2.0
    gpus: float = 0.0


@dataclass(frozen=True)
class Setting:
    """What an experiment is asked for on the command line."""

    env: str
    scale: Scale
    goal: str | None = None
    kb: str | None = None


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    cells: Callable[[Setting], list[Cell]]
    table: dict = field(default_factory=dict)
    """How the table reads: {"rows": label, "columns": label, "value": "goal"|...}."""
    sizes: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per scale, the budget its goal needs in place of the scale's (Eat Plant's wait
    does not fit the ``cpu`` scale's 1M frames per skill): ``frames_per_skill``,
    ``total_frames``, ``eval_every``. The command line's sizes override both."""


def experiment_scale(name: str, scale: str, **asked: int | None) -> Scale:
    """The scale experiment ``name`` runs at: the scale's sizes, then the experiment's
    own for that scale, then what the command line asked for (``None``: not asked)."""
    sized = replace(SCALES[scale], **EXPERIMENTS[name].sizes.get(scale, {}))
    return replace(sized, **{k: v for k, v in asked.items() if v is not None})


def _goal(setting: Setting, default: dict[str, str]) -> str:
    return setting.goal or default[setting.scale.name]


def _train(setting: Setting, goal: str, *extra: str) -> tuple[str, ...]:
    s = setting.scale
    argv = ["train", "--env", setting.env, "--goal", goal, *s.sizes]
    argv += ["--frames-per-skill", str(s.frames_per_skill)]
    if s.total_frames:
        argv += ["--total-frames", str(s.total_frames)]
    if s.eval_every is not None:
        argv += ["--eval-every", str(s.eval_every)]
    if setting.kb:
        argv += ["--kb", setting.kb]
    return (*argv, *extra)


def _baseline(setting: Setting, algo: str, *extra: str) -> tuple[str, ...]:
    s = setting.scale
    argv = ["baseline", algo, "--env", setting.env, *s.sizes]
    if s.eval_every is not None:
        argv += ["--eval-every", str(s.eval_every)]
    return (*argv, *extra)


SHORT = {"smoke": "place_table", "cpu": "make_stone_pickaxe", "paper": "collect_diamond"}
CRAFTAX_SHORT = {"smoke": "place_table", "cpu": "make_stone_pickaxe", "paper": "enter_dungeon"}


def _default_goal(setting: Setting) -> str:
    return _goal(setting, SHORT if setting.env == "classic" else CRAFTAX_SHORT)


# -- the experiments --------------------------------------------------------------------
def _sweep(setting: Setting, flag: str, values, key: str, row) -> list[Cell]:
    """One SCALAR cell per value of ``flag`` on the default goal."""
    goal = _default_goal(setting)
    return [
        Cell(f"{key}-{v}", {"row": row(v), "column": "SCALAR"}, _train(setting, goal, flag, str(v)))
        for v in values
    ]


def reset_cells(setting: Setting) -> list[Cell]:
    """Figure 4: Frontier Checkpointing's restore probability."""
    values = ("0", "0.5", "0.9", "0.99")
    return _sweep(setting, "--reset-prob", values, "reset", lambda v: f"α_reset = {v}")


def graduation_cells(setting: Setting) -> list[Cell]:
    """The α_grad ablation: the success rate at which a prerequisite graduates."""
    values = ("0.1", "0.3", "0.5", "0.9")
    return _sweep(setting, "--graduate-at", values, "graduate", lambda v: f"α_grad = {v}")


def sharing_cells(setting: Setting) -> list[Cell]:
    """How many hidden layers SCALAR-FC's experts share (paper: 1)."""
    row = lambda k: f"{k} shared layer" + ("s" if k != 1 else "")  # noqa: E731
    return _sweep(setting, "--shared-layers", range(4), "shared", row)


def experts_cells(setting: Setting) -> list[Cell]:
    """Which experts an update trains: the plan's jointly (the authors' code, §3) or the
    target's alone (Appendix D), ``--train-experts``."""
    rows = {"plan": "the plan's experts", "target": "the target's expert alone"}
    return _sweep(setting, "--train-experts", tuple(rows), "experts", rows.get)


def survival_cells(setting: Setting) -> list[Cell]:
    """What a review of deaths from a need pays for, ``--survival-review``: the need that
    ran out first, or every need the failures ended without. On Eat Plant (any scale),
    with the placing a step of its own (``--no-ephemeral-substitution``, as its runs in
    docs/results.md), so that the plant is placed by a rewarded skill."""
    goal = _goal(setting, {"smoke": "eat_plant", "cpu": "eat_plant", "paper": "eat_plant"})
    rows = {"first": "the need that ran out first", "exhausted": "every need run out"}
    # with a stone sword the plan routes 9 distinct skills, over the default bound of 8
    flags = ("--no-ephemeral-substitution", "--max-active", "12", "--survival-review")
    return [
        Cell(f"survival-{v}", {"row": rows[v], "column": goal}, _train(setting, goal, *flags, v))
        for v in rows
    ]


def analysis_cells(setting: Setting) -> list[Cell]:
    """Without trajectory analysis, and Figure 3's resources before the goal."""
    goal = _goal(
        setting, {"smoke": "place_table", "cpu": "make_stone_pickaxe", "paper": "eat_plant"}
    )
    return [
        Cell("analysis", {"row": "SCALAR", "column": goal}, _train(setting, goal)),
        Cell(
            "no-analysis",
            {"row": "SCALAR w/o trajectory analysis", "column": goal},
            _train(setting, goal, "--no-analysis"),
        ),
    ]


RECIPE_VARIANTS = {
    "smoke": ("none", "table_3_wood"),
    "cpu": ("none", "table_3_wood"),
    "paper": ("none", "iron_pickaxe_2_iron", "iron_pickaxe_2_wood", "iron_sword_3_iron")
    + ("table_3_wood",),
}


def recipe_cells(setting: Setting) -> list[Cell]:
    """Table 2: PPO-FC at equal frames, SCALAR without and with analysis, per variant."""
    goal = _goal(
        setting, {"smoke": "place_table", "cpu": "make_wood_pickaxe", "paper": "collect_diamond"}
    )
    cells = []
    for variant in RECIPE_VARIANTS[setting.scale.name]:
        changed = () if variant == "none" else ("--recipes", variant)
        scalar = f"{variant}/scalar"
        cells += [
            Cell(
                scalar,
                {"row": variant, "column": "SCALAR + analysis"},
                _train(setting, goal, *changed),
            ),
            Cell(
                f"{variant}/scalar-no-analysis",
                {"row": variant, "column": "SCALAR (--no-analysis)"},
                _train(setting, goal, *changed, "--no-analysis"),
            ),
            Cell(
                f"{variant}/ppo-fc",
                {"row": variant, "column": "PPO-FC at equal frames", "achievement": goal},
                _baseline(setting, "ppo-fc", *changed),
                kind="baseline",
                frames_like=scalar,
            ),
        ]
    return cells


def main_cells(setting: Setting) -> list[Cell]:
    """Table 1 and Figure 2: every registered baseline, SCALAR-FC and SCALAR-TRXL."""
    from scalar.algos import names

    default = {"smoke": "place_table", "cpu": "make_stone_pickaxe"}
    default["paper"] = "collect_diamond" if setting.env == "classic" else "enter_dungeon"
    goals = [g for g in _goal(setting, default).split(",") if g]
    frames = str(setting.scale.baseline_frames)
    cells = [
        Cell(
            f"baseline/{algo}",
            {"row": algo.upper(), "column": ",".join(goals)},
            _baseline(setting, algo, "--frames", frames),
            kind="baseline",
        )
        for algo in names("baseline")
    ]
    for goal in goals:
        for backbone, label in (("fc", "SCALAR-FC"), ("trxl", "SCALAR-TRXL")):
            extra = ("--backbone", "trxl") if backbone == "trxl" else ()
            cells.append(
                Cell(
                    f"{goal}/scalar-{backbone}",
                    {"row": label, "column": goal},
                    _train(setting, goal, *extra),
                )
            )
    return cells


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment("main", "Table 1 and Figure 2: SCALAR against the baselines", main_cells),
        Experiment("recipes", "Table 2: changed crafting recipes", recipe_cells),
        Experiment("reset", "Figure 4: Frontier Checkpointing's restore probability", reset_cells),
        Experiment("graduation", "The graduation threshold α_grad", graduation_cells),
        Experiment("sharing", "Shared hidden layers of SCALAR-FC", sharing_cells),
        Experiment(
            "experts", "Experts trained per update: the plan's or the target's", experts_cells
        ),
        Experiment(
            "survival",
            "Survival reviews: the first need run out, or all",
            survival_cells,
            # docs/results.md's eat_plant runs: 20M in all, 2M per prerequisite
            sizes={
                "cpu": {
                    "frames_per_skill": 2_000_000,
                    "total_frames": 20_000_000,
                    "eval_every": 1_000_000,
                }
            },
        ),
        Experiment("analysis", "Trajectory analysis, and Figure 3's resources", analysis_cells),
    )
}
