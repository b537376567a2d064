"""Throughput benchmark (not a timed test): raw Craftax vs wrapped env vs PPO-FC.

Usage: python benchmarks/throughput.py [--env classic] [--num-envs 1024 ...] [--hidden 512]
Prints steps/s and ratios measured in one process; writes benchmarks/results/*.json.
Targets: wrapped/raw_reset >= 0.9 at 1024 envs (issue 2); with --scalar, SCALAR training
SPS / PPO-FC training SPS >= 0.85 at 8 skills (issue 4).
"""

from __future__ import annotations

import argparse
import json
import platform
from datetime import datetime
from pathlib import Path

from scalar import jaxcache
from scalar.cli.progress import print_bench, print_scalar_bench
from scalar.experiments.bench import run_bench, run_scalar_bench


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="classic", choices=["classic", "craftax"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1024])
    parser.add_argument("--hidden", type=int, default=512)
    parser.add_argument("--steps", type=int, default=32)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--no-ppo", action="store_true")
    parser.add_argument("--scalar", action="store_true", help="SCALAR vs PPO-FC over 1-16 skills")
    parser.add_argument(
        "--train-experts",
        nargs="+",
        default=["plan"],
        choices=["plan", "target"],
        help="with --scalar: the update rules to time",
    )
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    jaxcache.enable()
    results = []
    for n in args.num_envs:
        res = run_bench(
            args.env,
            n,
            args.hidden,
            args.steps,
            args.rounds,
            () if args.no_ppo else ("ppo-fc",),
            print,
        )
        print_bench(res)
        results.append(res.to_dict() | {"machine": platform.machine(), "cpus": _cpus()})
        results[-1]["peak_device_bytes"] = _peak_bytes()
        if args.scalar:
            sres = run_scalar_bench(
                args.env,
                n,
                args.hidden,
                args.steps,
                rounds=args.rounds,
                log=print,
                train_experts=tuple(args.train_experts),
            )
            print_scalar_bench(sres)
            results.append(sres | {"machine": platform.machine(), "cpus": _cpus()})
    out = args.out or Path(__file__).parent / "results" / (
        f"throughput-{args.env}-{datetime.now():%Y%m%d-%H%M%S}.json"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")


def _peak_bytes() -> int | None:
    """Peak bytes in use on the first device so far (None where the backend keeps no
    statistics, as on the CPU)."""
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


if __name__ == "__main__":
    main()
