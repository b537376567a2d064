"""Seeds of a baseline, one after another against one vmapped program (``--vmap-seeds``).

Runs ``scalar baseline ALGO --seeds N`` twice through the real CLI, in one sitting:
sequentially (N programs, one at a time), then with ``--vmap-seeds`` (the N seeds'
states stacked, one update). Each mode runs in its own process tree, so its peak RSS is
its own. Curves are off, so the wall time is training (compilation included, reported
apart from the status files' training time). On a CPU the vmapped program does the same
arithmetic on the same cores, so expect a ratio near 1 at sizes that already fill them;
a GPU is where one program for N seeds pays.

    .venv/bin/python benchmarks/seeds.py [--algo ppo-fc] [--seeds 3] [--frames 500000]
        [--preset cpu] [--out benchmarks/results/seeds.json]

Do not time it while another job shares the CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

_CHILD = (
    "import resource, subprocess, sys\n"
    "code = subprocess.run(sys.argv[1:]).returncode\n"
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(code)\n"
)


def run_mode(argv: list[str], out: Path, vmap: bool) -> dict:
    """Wall time, peak RSS and per-seed training time of one mode."""
    command = [sys.executable, "-m", "scalar.cli.main", *argv, "--out", str(out)]
    if vmap:
        command.append("--vmap-seeds")
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD, *command], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    peak_kib = int(proc.stderr.strip().splitlines()[-1])
    seeds = []
    for status in sorted(out.glob("seed-*/status.json")):
        s = json.loads(status.read_text())
        seeds.append({"seed_dir": status.parent.name, "frames": s.get("frames"),
                      "wall_time_s": s.get("wall_time_s")})  # fmt: skip
    frames = sum(s["frames"] or 0 for s in seeds)
    return {
        "vmap": vmap,
        "wall_s": round(wall, 1),
        "frames": frames,
        "frames_per_s": round(frames / wall, 1),
        "peak_rss_gib": round(peak_kib / 1024**2, 2),
        "seeds": seeds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="ppo-fc")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=500_000)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--env", default="classic")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.seeds < 2:
        parser.error("--seeds must be at least 2")
    argv = ["baseline", args.algo, "--env", args.env, "--preset", args.preset]
    argv += ["--frames", str(args.frames), "--seeds", str(args.seeds), "--eval-every", "0"]
    with tempfile.TemporaryDirectory() as tmp:
        # the same persistent compilation cache for both modes, empty at the start, so
        # neither gains from programs the other (or an earlier run) compiled
        os.environ["SCALAR_JAX_CACHE"] = str(Path(tmp) / "jax-cache")
        sequential = run_mode(argv, Path(tmp) / "sequential", vmap=False)
        vmapped = run_mode(argv, Path(tmp) / "vmapped", vmap=True)
    result = {
        "when": datetime.now().isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
        "command": "scalar " + " ".join(argv),
        "sequential": sequential,
        "vmapped": vmapped,
        "vmapped_over_sequential_speed": round(sequential["wall_s"] / vmapped["wall_s"], 3),
        "vmapped_over_sequential_memory": round(
            vmapped["peak_rss_gib"] / sequential["peak_rss_gib"], 3
        ),
    }
    print(json.dumps(result, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
