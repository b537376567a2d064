"""The jitted core never imports the LLM, planner or CLI layers."""

import subprocess
import sys

CORE = [
    "scalar.envs.craftax",
    "scalar.envs.vec",
    "scalar.symbolic.phi",
    "scalar.rl.algorithm",
    "scalar.rl.skeleton",
    "scalar.rl.ppo",
    "scalar.rl.networks",
    "scalar.rl.checkpoint",
    "scalar.algos.ppo_fc",
    "scalar.algos.ppo_rnd",
    "scalar.algos.ppo_rnn",
    "scalar.algos.ppo_trxl",
    "scalar.algos.pqn",
    "scalar.algos.pqn_rnn",
    "scalar.rl.transformer_xl",
    "scalar.rl.q_learning",
    "scalar.rl.q_skeleton",
    "scalar.rl.batch_renorm",
    "scalar.algos.scalar.learner",
    "scalar.algos.scalar.moe",
    "scalar.algos.scalar.chain",
    "scalar.algos.scalar.record",
    "scalar.algos.scalar.network",
    "scalar.algos.scalar.trxl",
]
HOST = ("scalar.llm", "scalar.planner", "scalar.cli")


def test_core_modules_load_no_host_layer():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in CORE)
        + f"bad = sorted(m for m in sys.modules if m.startswith({HOST!r}))\n"
        + "assert not bad, bad\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
