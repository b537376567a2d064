"""What every command module shares: the console, the one-line error, run helpers."""

from __future__ import annotations

import sys
from datetime import datetime
from pathlib import Path
from typing import NoReturn

import typer
from rich.console import Console

from scalar.symbolic.registry import ENV_NAMES

console = Console(stderr=True, soft_wrap=not sys.stderr.isatty())
"""Into a file or a pipe (nohup, CI, a cluster job's log) a long line (a plan, a
progress line) stays one line instead of being cut at rich's default 80 columns."""


def fail(message: str) -> NoReturn:
    """One clear line on stderr, exit code 2."""
    console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def check_env(env: str) -> str:
    if env not in ENV_NAMES:
        fail(f"unknown env {env!r}; choose one of {', '.join(ENV_NAMES)}")
    return env


RECIPES_HELP = (
    "Crafting recipes: a variant (table_3_wood, iron_pickaxe_2_iron, iron_pickaxe_2_wood, "
    "iron_sword_3_iron), a JSON recipe table, or none (the game's)."
)


RESET_RESERVE_HELP = (
    "Fresh worlds kept in reserve for resets, one per this many envs, refilled only where "
    "there is room (0: Craftax_Baselines' optimistic resets, a batch every step)."
)


def check_reset_reserve(value: int) -> int:
    if value < 0:
        fail(f"--reset-reserve must be >= 0 (0: optimistic resets), got {value}")
    return value


EVAL_EVERY_HELP = (
    "Frames between evaluations on fresh worlds, no restores (RUN_DIR/evals.jsonl); 0: none."
)


def parse_recipes(spec: str | None, env: str):
    """``--recipes``: the Recipes it names (None: the game's), or fail with one line."""
    from scalar.envs.recipes import RecipeError, load_recipes

    if spec is None:
        return None
    try:
        return load_recipes(spec, env)
    except RecipeError as err:
        fail(str(err) if str(err).startswith("--recipes") else f"--recipes {spec}: {err}")


def _sigterm_as_interrupt() -> None:
    """Treat SIGTERM (kill, timeout, a cluster scheduler) like Ctrl-C: mark the run."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _default_out(kind: str, env: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{kind}-{env}-{stamp}"


def progress_of(run) -> dict:
    """What status.json says about progress (frames, skills, budgets, wall time, curves,
    compilations), kept when the state changes."""
    try:
        status = run.status
    except Exception:  # noqa: BLE001 - an unreadable status has nothing to keep
        return {}
    return {k: v for k, v in status.items() if k not in ("state", "error")}


def mark_running(run) -> None:
    """A resumed run says so at once, not at its first checkpoint: until then its
    status.json still read ``interrupted`` beside the process that owns it."""
    run.set_status("running", **progress_of(run))
