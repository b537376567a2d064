"""The host loop around any registered baseline: logging, checkpoints, status, resume.

One loop serves every ``kind="baseline"`` entry of the registry: it builds the
learner the entry names, calls its jitted ``update`` and writes the run directory.
A checkpoint holds the whole learner state except the envs (parameters, optimiser
moments, RNG key, update count, normalisers), so ``scalar resume`` continues the
same optimisation; only the episodes in flight at the checkpoint start afresh.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import jax
import numpy as np

from scalar.algos import get_algorithm
from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.experiments.curves import Curves
from scalar.experiments.evaluate import Evaluator, crafter_score
from scalar.experiments.rundir import RunDir
from scalar.experiments.sinks import Sink
from scalar.rl.algorithm import Algorithm, config_from_dict, config_to_dict
from scalar.rl.checkpoint import (
    read_item,
    read_meta,
    restore_into,
    state_dict,
    write_checkpoint,
)
from scalar.rl.config import derive
from scalar.rl.skeleton import check_finite


@dataclass(frozen=True)
class BaselineRunConfig:
    """What ``scalar baseline ALGO`` resolves its flags into (config.json)."""

    algo: str
    """Registry name (``ppo-fc``, ``ppo-rnd``, ...)."""
    env: EnvConfig
    config: Any
    """The algorithm's config dataclass (``Algorithm.config_type``)."""
    frames: int
    seed: int = 0
    log_every: int = 1
    """Updates between metric records."""
    checkpoint_every: int = 50
    """Updates between checkpoints (the final one is always written)."""
    keep_checkpoints: int = 2
    """Most recent checkpoints kept (older ones are deleted once a newer one is whole)."""
    eval_every: int = 0
    """Frames between evaluations on fresh worlds (evals.jsonl, the curves); 0: none."""
    eval_episodes: int = 256

    @property
    def algorithm(self) -> Algorithm:
        return get_algorithm(self.algo)

    def to_dict(self) -> dict:
        return {
            "algo": self.algo,
            "env": self.env.to_dict(),
            "config": config_to_dict(self.config),
            "frames": self.frames,
            "seed": self.seed,
            "log_every": self.log_every,
            "checkpoint_every": self.checkpoint_every,
            "keep_checkpoints": self.keep_checkpoints,
            "eval_every": self.eval_every,
            "eval_episodes": self.eval_episodes,
            "derived": asdict(derive(self.config, self.frames)),
        }

    @classmethod
    def from_dict(cls, d: dict) -> BaselineRunConfig:
        """Rebuild from config.json; ValueError names what is wrong."""
        if not isinstance(d, dict):
            raise ValueError("config.json: expected an object")
        algorithm = get_algorithm(d.get("algo", "?"))
        try:
            return cls(
                algo=algorithm.name,
                env=config_from_dict(EnvConfig, d["env"]),
                config=config_from_dict(algorithm.config_type, d["config"]),
                frames=int(d["frames"]),
                seed=int(d.get("seed", 0)),
                log_every=int(d.get("log_every", 1)),
                checkpoint_every=int(d.get("checkpoint_every", 50)),
                keep_checkpoints=int(d.get("keep_checkpoints", 2)),
                eval_every=int(d.get("eval_every", 0)),
                eval_episodes=int(d.get("eval_episodes", 256)),
            )
        except KeyError as err:
            raise ValueError(f"config.json: missing field {err}") from None


class MetricsAccumulator:
    """Sums episode statistics over updates until the next log record."""

    def __init__(self, achievement_names: Sequence[str]):
        self.names = list(achievement_names)
        self.reset()

    def reset(self) -> None:
        self.episodes = 0.0
        self.return_sum = 0.0
        self.length_sum = 0.0
        self.counts = np.zeros(len(self.names))
        self.losses: list[dict] = []
        self.scalars: list[dict] = []

    SUMS = ("episodes", "return_sum", "length_sum", "achievement_counts", "loss")

    def add(self, metrics: dict) -> None:
        self.episodes += float(metrics["episodes"])
        self.return_sum += float(metrics["return_sum"])
        self.length_sum += float(metrics["length_sum"])
        self.counts += np.asarray(metrics["achievement_counts"])
        self.losses.append({k: float(v) for k, v in metrics["loss"].items()})
        # anything else an algorithm reports per update (lr, intrinsic reward, ...)
        self.scalars.append(
            {k: float(v) for k, v in metrics.items() if k not in self.SUMS and np.ndim(v) == 0}
        )

    def record(self) -> dict:
        n = self.episodes
        out: dict = {"episodes": int(n)}
        if n > 0:
            out["return_mean"] = self.return_sum / n
            out["length_mean"] = self.length_sum / n
            out["achievements"] = {k: float(c / n) for k, c in zip(self.names, self.counts)}
        if self.losses:
            out["loss"] = {k: float(np.mean([d[k] for d in self.losses])) for k in self.losses[0]}
        if self.scalars:
            out["train"] = {
                k: float(np.mean([d[k] for d in self.scalars])) for k in self.scalars[0]
            }
        return out


def leading_achievements(record: dict, top: int = 4) -> list[tuple[str, float]]:
    rates = record.get("achievements") or {}
    return sorted(rates.items(), key=lambda kv: -kv[1])[:top]


def _resume_point(run: RunDir, state) -> tuple[Any, int]:
    """(state, update) from the run's latest checkpoint; ``state`` gives the envs.

    The envs (and a recurrent agent's memory) start fresh episodes: they are not saved.
    """
    ckpt = run.latest_checkpoint()
    if ckpt is None:
        return state, 0
    meta = read_meta(ckpt)
    restored = restore_into(state.replace(runner=None), read_item(ckpt, "state"), str(ckpt))
    return restored.replace(runner=state.runner), int(meta["update"])


def train_baseline(
    cfg: BaselineRunConfig,
    run: RunDir,
    sinks: Sequence[Sink] = (),
    progress: Callable[[dict], None] | None = None,
    resume: bool = False,
) -> dict:
    """Train ``cfg.algo`` for ``cfg.frames`` frames in ``run``; returns the last record.

    ``progress`` receives every record (the CLI draws its live view from it). With
    ``resume`` the run continues from its latest checkpoint. On Ctrl-C a checkpoint
    is written and the run is marked ``interrupted``; another exception marks it
    ``failed`` with the reason.
    """
    algorithm = cfg.algorithm
    env = CraftaxEnv(cfg.env)
    learner = algorithm.make_learner(env, cfg.config, cfg.frames)
    derived = learner.derived
    try:
        state = learner.init(jax.random.PRNGKey(cfg.seed))
        first_update = 0
        if resume:
            state, first_update = _resume_point(run, state)
            run.truncate_metrics(first_update)
    except Exception as err:
        run.set_status("failed", error=f"{type(err).__name__}: {err}")
        raise
    acc = MetricsAccumulator([n.lower() for n in env.registry.achievements])
    record: dict = {}
    update = first_update
    frames = update * derived.frames_per_update
    start = last_time = time.perf_counter()
    last_frames = frames
    compile_s = None
    prior_wall = float(run.status.get("wall_time_s", 0.0)) if resume else 0.0
    curves = Curves(run, cfg.eval_every, resume, frames)
    if curves.on:
        if resume:
            run.truncate_evals(frames)
        curves.evaluator = Evaluator(
            cfg.env,
            lambda params: algorithm.make_policy(learner.network_config, params),
            algorithm.name,
            cfg.eval_episodes,
        )

    def checkpoint(update: int) -> None:
        meta = {
            "algo": algorithm.name,
            "network": learner.network_config.to_dict(),
            "env": cfg.env.to_dict(),
            "frames": update * derived.frames_per_update,
            "update": update,
        }
        write_checkpoint(
            run.checkpoint_path(update), {"state": state_dict(state.replace(runner=None))}, meta
        )
        run.prune_checkpoints(cfg.keep_checkpoints)

    def status(state_name: str, **fields) -> None:
        run.set_status(
            state_name,
            frames=frames,
            update=update,
            total_frames=derived.total_frames,
            wall_time_s=prior_wall + time.perf_counter() - start,
            compile_s=compile_s,
            **curves.status(),
            **fields,
        )

    try:
        for update in range(first_update + 1, derived.num_updates + 1):
            state, metrics = learner.update(state)
            metrics = jax.device_get(metrics)
            check_finite(metrics, update)
            if compile_s is None:
                compile_s = time.perf_counter() - start
            acc.add(metrics)
            frames = update * derived.frames_per_update
            if update % cfg.log_every == 0 or update == derived.num_updates:
                now = time.perf_counter()
                record = {
                    "update": update,
                    "frames": frames,
                    "total_frames": derived.total_frames,
                    "sps": (frames - last_frames) / max(now - last_time, 1e-9),
                    "elapsed_s": prior_wall + now - start,
                    **acc.record(),
                }
                last_time, last_frames = now, frames
                acc.reset()
                for sink in sinks:
                    sink.write(record)
                if progress:
                    progress(record)
            if curves.due(frames) or (curves.on and update == derived.num_updates):
                wall = prior_wall + time.perf_counter() - start
                point = curves.evaluate(state.params, frames, wall, headline=crafter_score)
                last_time += point["eval_s"]  # training SPS leaves the evaluation out
            if update % cfg.checkpoint_every == 0 and update < derived.num_updates:
                checkpoint(update)
                status("running")
    except KeyboardInterrupt:
        checkpoint(update)
        status("interrupted")
        raise
    except Exception as err:
        status("failed", error=f"{type(err).__name__}: {err}")
        raise
    checkpoint(derived.num_updates)
    train_s = time.perf_counter() - start - (compile_s or 0.0) - curves.eval_s
    steady = (derived.num_updates - first_update - 1) * derived.frames_per_update
    status(
        "finished",
        compilations=learner.trace_count,
        sps_after_compile=steady / train_s if train_s > 0 and steady > 0 else None,
    )
    return record
