"""The host loop around a jitted learner: logging, checkpoints, status (PPO-FC)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import jax
import numpy as np

from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.experiments.rundir import RunDir
from scalar.experiments.sinks import Sink
from scalar.rl.checkpoint import save_policy
from scalar.rl.config import PPOConfig, derive
from scalar.rl.learner import PPOLearner


@dataclass(frozen=True)
class BaselineRunConfig:
    """What ``scalar baseline ppo-fc`` resolves its flags into."""

    algo: str
    env: EnvConfig
    ppo: PPOConfig
    frames: int
    seed: int = 0
    log_every: int = 1
    """Updates between metric records."""
    checkpoint_every: int = 50
    """Updates between policy checkpoints (the final one is always written)."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["derived"] = asdict(derive(self.ppo, self.frames))
        return d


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

    def add(self, metrics: dict) -> None:
        self.episodes += float(metrics["episodes"])
        self.return_sum += float(metrics["return_sum"])
        self.length_sum += float(metrics["length_sum"])
        self.counts += np.asarray(metrics["achievement_counts"])
        self.losses.append({k: float(v) for k, v in metrics["loss"].items()})

    def record(self) -> dict:
        n = self.episodes
        out: dict = {"episodes": int(n)}
        if n > 0:
            out["return_mean"] = self.return_sum / n
            out["length_mean"] = self.length_sum / n
            out["achievements"] = {k: float(c / n) for k, c in zip(self.names, self.counts)}
        if self.losses:
            out["loss"] = {k: float(np.mean([d[k] for d in self.losses])) for k in self.losses[0]}
        return out


def leading_achievements(record: dict, top: int = 4) -> list[tuple[str, float]]:
    rates = record.get("achievements") or {}
    return sorted(rates.items(), key=lambda kv: -kv[1])[:top]


def train_baseline(
    cfg: BaselineRunConfig,
    run: RunDir,
    sinks: Sequence[Sink] = (),
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Train PPO-FC for ``cfg.frames`` frames, writing into ``run``; returns the last record.

    ``progress`` receives every record (the CLI draws its progress bar from it).
    On Ctrl-C a checkpoint is written and the run is marked ``interrupted``.
    """
    env = CraftaxEnv(cfg.env)
    learner = PPOLearner(env, cfg.ppo, cfg.frames)
    derived = learner.derived
    state = learner.init(jax.random.PRNGKey(cfg.seed))
    acc = MetricsAccumulator([n.lower() for n in env.registry.achievements])
    record: dict = {}
    frames = 0
    start = last_time = time.perf_counter()
    last_frames = 0
    update = 0

    def checkpoint(update: int) -> None:
        save_policy(
            run.checkpoint_path(update),
            state.params,
            learner.network_config,
            cfg.env,
            {"algo": cfg.algo, "frames": frames, "update": update},
        )

    try:
        for update in range(1, derived.num_updates + 1):
            state, metrics = learner.update(state)
            acc.add(jax.device_get(metrics))
            frames = update * derived.frames_per_update
            if update % cfg.log_every == 0 or update == derived.num_updates:
                now = time.perf_counter()
                record = {
                    "update": update,
                    "frames": frames,
                    "total_frames": derived.total_frames,
                    "sps": (frames - last_frames) / max(now - last_time, 1e-9),
                    "elapsed_s": now - start,
                    **acc.record(),
                }
                last_time, last_frames = now, frames
                acc.reset()
                for sink in sinks:
                    sink.write(record)
                if progress:
                    progress(record)
            if update % cfg.checkpoint_every == 0 and update < derived.num_updates:
                checkpoint(update)
    except KeyboardInterrupt:
        checkpoint(update)
        run.set_status("interrupted", frames=frames, update=update)
        raise
    except Exception as err:
        run.set_status("failed", frames=frames, update=update, error=f"{type(err).__name__}: {err}")
        raise
    checkpoint(derived.num_updates)
    run.set_status(
        "finished",
        frames=frames,
        update=derived.num_updates,
        wall_time_s=time.perf_counter() - start,
        compilations=learner.trace_count,
    )
    return record
