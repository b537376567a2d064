"""Peak memory of one training update, per algorithm, at a named preset.

XLA's buffer assignment for the compiled ``update`` gives the bytes the update
needs: its arguments (the learner state, envs included), outputs, and the temporary
buffers live at the peak. That is what a device must hold, measured without running
the update, so the paper presets can be checked on a laptop before they go to a GPU.
With ``--run`` the update also runs once and the process's peak RSS is reported
(CPU only; includes Python and the compiler).

    .venv/bin/python benchmarks/memory.py ppo-trxl --preset paper
    .venv/bin/python benchmarks/memory.py ppo-fc ppo-trxl pqn --preset cpu --run
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import jax

from scalar.algos import get_algorithm, names
from scalar.envs.craftax import CraftaxEnv, EnvConfig

GIB = 1024**3


def measure(algo: str, preset: str, env_name: str, run: bool, overrides: dict) -> dict:
    algorithm = get_algorithm(algo)
    config = algorithm.preset(preset, **overrides)
    learner = algorithm.make_learner(CraftaxEnv(EnvConfig(env_name)), config, 10**12)
    state = learner.init(jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    compiled = jax.jit(learner._update, donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - t0
    stats = compiled.memory_analysis()
    out = {
        "algo": algo,
        "preset": preset,
        "env": env_name,
        "num_envs": config.num_envs,
        "num_steps": config.num_steps,
        "compile_s": round(compile_s, 1),
        "state_gib": sum(x.nbytes for x in jax.tree.leaves(state)) / GIB,
    }
    if stats is not None:
        args = stats.argument_size_in_bytes
        outs = stats.output_size_in_bytes
        alias = stats.alias_size_in_bytes
        temp = stats.temp_size_in_bytes
        out |= {
            "argument_gib": args / GIB,
            "output_gib": outs / GIB,
            "temp_gib": temp / GIB,
            # donated arguments alias their outputs, so they are counted once
            "peak_gib": (args + outs - alias + temp) / GIB,
        }
    if run:
        t0 = time.perf_counter()
        state, metrics = compiled(state)
        jax.block_until_ready(metrics)
        out["update_s"] = round(time.perf_counter() - t0, 1)
        out["max_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("algos", nargs="+", help=f"registered baselines: {', '.join(names('baseline'))}")
    p.add_argument("--preset", default="paper")
    p.add_argument("--env", default="classic", choices=["classic", "craftax"])
    p.add_argument("--run", action="store_true", help="also run one update (peak RSS)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", help="write the results here")
    a = p.parse_args(argv)
    rows = []
    for algo in a.algos:
        from scalar.rl.algorithm import parse_setting

        config_type = get_algorithm(algo).config_type
        overrides = dict(parse_setting(config_type, item) for item in a.set)
        row = measure(algo, a.preset, a.env, a.run, overrides)
        rows.append(row)
        bits = [f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()]
        print(", ".join(bits), flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    sys.exit(main())
