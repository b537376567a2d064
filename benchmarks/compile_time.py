"""Seconds to trace, lower and compile one training update, per algorithm.

A run compiles its update once; a test suite compiles dozens of them at tiny sizes, so
compile time is what a cold ``make test`` and the first minute of every run wait on.
This prints, for each registered baseline and for SCALAR-FC and SCALAR-TRXL on
Craftax-Classic, the seconds JAX spent lowering and XLA compiling ``update``, and the
size of the optimised HLO module. Nothing is cached (the persistent cache is off).

    .venv/bin/python benchmarks/compile_time.py --preset smoke
    .venv/bin/python benchmarks/compile_time.py --preset cpu --algos ppo-fc,scalar
    JAX_DISABLE_MOST_OPTIMIZATIONS=1 ...   # as the tests compile (tests/conftest.py)

Compare two commits by running it at each, one after the other, on an idle machine;
the last two columns are the shares of the machine's CPU the host stole and other
processes used while it compiled (``scalar.experiments.cpu_meter``): compile times on a
shared virtual machine move by a third between repeats, so read them with those.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax

SCALARS = ("scalar", "scalar-trxl")


def learner_for(name: str, env, preset: str):
    """(learner, state) of ``name`` at ``preset``'s sizes."""
    if name in SCALARS:
        from scalar.algos.scalar.chain import PlanArrays
        from scalar.algos.scalar.learner import ScalarConfig, ScalarLearner
        from scalar.algos.scalar.trxl import ScalarTRXLLearner
        from scalar.skills.compile import compile_skills, skill_index
        from scalar.skills.kb import load_bundled_kb

        kb = load_bundled_kb("classic")
        scalar = ScalarConfig()
        if name == "scalar-trxl":
            from scalar.algos.ppo_trxl import ALGORITHM as TRXL

            ppo = TRXL.preset(preset)
            scalar = ScalarConfig(depth=2, shared_layers=0, backbone="trxl")
            learner = ScalarTRXLLearner(env, ppo, scalar, 10**9)
        else:
            from scalar.algos.ppo_fc import ALGORITHM as FC

            learner = ScalarLearner(env, FC.preset(preset), scalar, frames_per_skill=10**9)
        table = compile_skills(kb.skills, env.registry, max_skills=scalar.max_skills)
        ids = skill_index(kb.skills)
        plan = PlanArrays.build(
            [(ids["Collect Wood"], 2), (ids["Place Table"], 1)], scalar.max_plan
        )
        return learner, learner.init(jax.random.PRNGKey(0), table, plan, reset_prob=0.9)
    from scalar.algos import get_algorithm

    algorithm = get_algorithm(name)
    learner = algorithm.make_learner(env, algorithm.preset(preset), 10**9)
    return learner, learner.init(jax.random.PRNGKey(0))


def measure(name: str, env, preset: str) -> dict:
    from scalar.experiments.cpu_meter import CpuMeter

    learner, state = learner_for(name, env, preset)
    meter = CpuMeter()
    mark = meter.start()
    t0 = time.perf_counter()
    lowered = learner.update.lower(state)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    share = meter.stop(mark)  # what the host stole and other processes used meanwhile
    return {
        "algorithm": name,
        "lower_s": round(t1 - t0, 2),
        "compile_s": round(t2 - t1, 2),
        "hlo_lines": compiled.as_text().count("\n"),
        "cpu": share.to_dict() if share else None,
    }


def main() -> None:
    from scalar import algos
    from scalar.envs.craftax import CraftaxEnv, EnvConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="smoke", help="an algorithm preset (smoke, cpu)")
    parser.add_argument("--algos", default=",".join([*algos.names("baseline"), *SCALARS]))
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    jax.config.update("jax_enable_compilation_cache", False)
    env = CraftaxEnv(EnvConfig("classic"))
    rows = []
    print(
        f"# {args.preset} preset, Craftax-Classic, jax {jax.__version__}, "
        f"{platform.node()}, {os.cpu_count()} CPUs, "
        f"optimisations {'off' if os.environ.get('JAX_DISABLE_MOST_OPTIMIZATIONS') else 'on'}"
    )
    print(f"{'algorithm':12s} {'lower s':>8s} {'compile s':>10s} {'HLO lines':>10s} steal others")
    for name in args.algos.split(","):
        row = measure(name.strip(), env, args.preset)
        rows.append(row)
        cpu = row["cpu"] or {}
        shares = " ".join(f"{cpu[k]:5.1%}" if k in cpu else "    -" for k in ("steal", "others"))
        print(
            f"{row['algorithm']:12s} {row['lower_s']:8.2f} {row['compile_s']:10.2f} "
            f"{row['hlo_lines']:10d} {shares}",
            flush=True,
        )
    total = sum(r["compile_s"] for r in rows)
    print(f"{'total':12s} {sum(r['lower_s'] for r in rows):8.2f} {total:10.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"preset": args.preset, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
