"""First-layer benchmark (not a timed test): the dense product against the structured
one (``scalar.rl.encoder``) over real observations, forward and forward + weight
gradient, at the minibatch sizes of the ``cpu`` and ``paper`` presets.

Usage: python benchmarks/encoder.py [--env classic] [--rounds 20]
Prints milliseconds per call
and speedups over dense, measured in one process with
the two interleaved, and writes benchmarks/results/encoder-*.json. Run it alone on the
machine: another job on the CPU makes the ratios meaningless.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import datetime
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from scalar.envs.craftax import make_env
from scalar.rl.encoder import LAYOUTS, structured_matmul

SIZES = {"cpu": (4096, 256), "paper": (8192, 512)}
"""Preset -> (minibatch rows, hidden width): 256 envs x 64 steps / 4 minibatches, and
1024 x 64 / 8."""


def observations(name: str, rows: int) -> jnp.ndarray:
    env = make_env(name)
    reset, observe = jax.jit(env.reset), jax.jit(env.observe)
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    obs = np.stack([np.asarray(observe(*reset(k)).obs) for k in keys])
    return jnp.asarray(np.resize(obs, (rows, obs.shape[1])))


def timed(fn, *args, rounds: int) -> float:
    jax.block_until_ready(fn(*args))
    start = time.perf_counter()
    for _ in range(rounds):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - start) / rounds * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="classic", choices=sorted(LAYOUTS))
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    layout = LAYOUTS[args.env]
    products = {
        "dense": lambda x, k: x @ k,
        "structured": lambda x, k: structured_matmul(x, k, layout),
    }
    results = []
    for preset, (rows, hidden) in SIZES.items():
        x = observations(args.env, rows)
        kernel = jax.random.normal(jax.random.PRNGKey(1), (x.shape[1], hidden)) * 0.05
        weights = jax.random.normal(jax.random.PRNGKey(2), (rows, hidden))
        calls = {}
        for name, product in products.items():
            calls[name, "forward"] = jax.jit(lambda x, k, p=product: jnp.tanh(p(x, k)))
            loss = lambda k, x, p=product, w=weights: (jnp.tanh(p(x, k)) * w).sum()  # noqa: E731
            calls[name, "forward+grad"] = jax.jit(jax.grad(loss))
        ms = {key: [] for key in calls}
        for _ in range(3):  # interleaved, so that a drift in machine load hits both
            for (name, kind), fn in calls.items():
                a = (x, kernel) if kind == "forward" else (kernel, x)
                ms[name, kind].append(timed(fn, *a, rounds=args.rounds))
        row = {"preset": preset, "rows": rows, "hidden": hidden, "obs_dim": int(x.shape[1])}
        for kind in ("forward", "forward+grad"):
            best = {name: min(ms[name, kind]) for name in products}
            row[kind] = {f"{name}_ms": t for name, t in best.items()}
            row[kind] |= {f"{name}_speedup": best["dense"] / t for name, t in best.items()}
            cols = "  ".join(
                f"{name} {t:6.1f} ms ({best['dense'] / t:.2f}x)" for name, t in best.items()
            )
            print(f"{args.env} {preset:5s} {rows}x{x.shape[1]} @ {hidden}: {kind:12s} {cols}")
        results.append(row)
    out = args.out or Path(__file__).parent / "results" / f"encoder-{args.env}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"when": datetime.now().isoformat(timespec="seconds"), "machine": platform.node()}
    meta |= {"processor": platform.processor(), "cpus": jax.local_device_count()}
    meta["backend"] = jax.default_backend()
    out.write_text(json.dumps({"meta": meta, "results": results}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
