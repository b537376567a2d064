"""A run whose updates go non-finite stops cleanly: one line, exit 2, status failed,
strict JSON metrics, and nothing saved holds a NaN."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from scalar.cli.main import app

TRUE_KB = str(Path(__file__).parents[1] / "data" / "kb" / "classic_true_recipes.json")
TINY = ["--preset", "smoke", "--set", "lr=1e38", "--eval-every", "0"]
runner = CliRunner()


def _strict(path: Path) -> list[dict]:
    def refuse(token):
        raise ValueError(f"non-JSON constant {token}")

    if not path.is_file():  # stopped before its first record
        return []
    return [json.loads(line, parse_constant=refuse) for line in path.read_text().splitlines()]


@pytest.mark.parametrize(
    "args",
    [
        [
            "baseline",
            "ppo-fc",
            "--frames",
            "2048",
            "--checkpoint-every",
            "1",
            "--log-every",
            "1",
            *TINY,
        ],
        [
            "baseline",
            "pqn",
            "--frames",
            "2048",
            "--checkpoint-every",
            "8",
            "--log-every",
            "1",
            *TINY,
        ],
        [
            "train",
            "--goal",
            "place_table",
            "--kb",
            TRUE_KB,
            "--no-analysis",
            "--frames-per-skill",
            "2048",
            *TINY,
        ],
    ],
    ids=["ppo-fc", "pqn", "scalar"],
)
def test_a_diverging_run_stops_with_one_line_and_nothing_nan_saved(tmp_path, args):
    run = tmp_path / "run"
    result = runner.invoke(app, [*args, "--out", str(run)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip() and "error" in line]
    assert len(lines) == 1 and "non-finite" in lines[0]
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "failed" and "non-finite" in status["error"]
    _strict(run / "metrics.jsonl")  # strict JSON, whatever the losses were
    import jax

    from scalar.rl.checkpoint import read_item

    saved = list((run / "checkpoints").glob("0*")) if args[0] == "baseline" else []
    if (run / "library" / "params").is_dir():
        saved.append(run / "library")
    for path in saved:
        item = read_item(path, "params" if path.name == "library" else "state")
        for leaf in jax.tree.leaves(item):
            leaf = np.asarray(leaf)
            if np.issubdtype(leaf.dtype, np.floating):
                assert np.isfinite(leaf).all(), path
