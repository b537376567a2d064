"""Curves during training: fresh-world evaluations every N frames into RUN_DIR/evals.jsonl.

Each point runs the policy as it stands on new worlds with no Frontier Checkpointing
restores (the protocol of ``scalar eval``, compiled once and called with the current
parameters), so a curve shows what the policy does, not the training-time rates of
episodes that begin from restored frontiers. Every record holds the frames, the wall
time, the evaluation's own seconds and its share of the run's wall time so far.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from scalar.experiments.rundir import RunDir

EVAL_SEED = 12345
"""The worlds every curve point plays (the same as ``scalar eval``'s default), so that
points, seeds and algorithms differ in their policy, not in their worlds."""


def default_eval_every(frames: int, points: int = 16) -> int:
    """About ``points`` evaluations over ``frames`` (at least 8 fall inside a run)."""
    return max(1, -(-frames // points))


class Curves:
    """When to evaluate, and the records; ``evaluator`` is set by the host loop."""

    def __init__(self, run: RunDir, every: int, resume: bool, frames: int):
        self.run, self.every, self.on = run, every, every > 0
        self.evaluator: Callable[..., Any] | None = None
        prior = [r for r in run.read_evals() if int(r.get("frames", 0)) <= frames] if resume else []
        self.points = len(prior)
        self.eval_s = float(sum(r.get("eval_s", 0.0) for r in prior))
        self.next = (frames // every + 1) * every if self.on else None
        self.last: dict | None = prior[-1] if prior else None

    def due(self, frames: int) -> bool:
        return self.on and frames >= self.next

    def evaluate(self, params, frames: int, wall_s: float, *args, headline=None) -> dict:
        """One point at ``frames`` (``wall_s``: the run's wall time before it)."""
        t0 = time.perf_counter()
        result = self.evaluator(params, *args, seed=EVAL_SEED)
        seconds = time.perf_counter() - t0
        self.eval_s += seconds
        self.points += 1
        self.next = (frames // self.every + 1) * self.every
        data = result if isinstance(result, dict) else result.to_dict()
        record = {
            "frames": frames,
            "elapsed_s": wall_s + seconds,
            "eval_s": seconds,
            "eval_share": self.eval_s / max(wall_s + seconds, 1e-9),
            **{k: v for k, v in data.items() if k not in ("policy", "env")},
        }
        if headline:
            record["headline"] = headline(data)
        self.run.append_eval(record)
        self.last = record
        return record

    def status(self) -> dict:
        """What status.json says of the curves."""
        if not self.on:
            return {}
        out: dict = {"eval_points": self.points, "eval_s": self.eval_s}
        if self.last is not None:
            out["last_eval"] = {
                k: self.last[k] for k in ("frames", "eval_share", "headline") if k in self.last
            }
        return out
