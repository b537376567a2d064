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
from dataclasses import asdict, dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos import get_algorithm
from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.envs.vec import RESERVE_COUNTERS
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
from scalar.rl.chunk import auto_updates_per_call
from scalar.rl.config import derive
from scalar.rl.devices import device_count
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
    updates_per_call: int = 0
    """Updates per jitted call (``scalar.rl.chunk``); 0: 1 on the CPU, 8 on an
    accelerator. Records, checkpoints and curve points keep their own granularity."""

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
            "updates_per_call": self.updates_per_call,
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
                env=config_from_dict(EnvConfig, EnvConfig.recorded(d["env"])),
                config=config_from_dict(algorithm.config_type, d["config"]),
                frames=int(d["frames"]),
                seed=int(d.get("seed", 0)),
                log_every=int(d.get("log_every", 1)),
                checkpoint_every=int(d.get("checkpoint_every", 50)),
                keep_checkpoints=int(d.get("keep_checkpoints", 2)),
                eval_every=int(d.get("eval_every", 0)),
                eval_episodes=int(d.get("eval_episodes", 256)),
                updates_per_call=int(d.get("updates_per_call", 0)),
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
        self.counters: dict[str, int] = {}

    SUMS = ("episodes", "return_sum", "length_sum", "achievement_counts", "loss")
    COUNTERS = RESERVE_COUNTERS
    """Running totals since the envs were reset (the run's start or its resume): the
    record keeps the latest."""

    def add(self, metrics: dict) -> None:
        self.episodes += float(metrics["episodes"])
        self.return_sum += float(metrics["return_sum"])
        self.length_sum += float(metrics["length_sum"])
        self.counts += np.asarray(metrics["achievement_counts"])
        self.losses.append({k: float(v) for k, v in metrics["loss"].items()})
        # anything else an algorithm reports per update (lr, intrinsic reward, ...)
        skip = self.SUMS + self.COUNTERS
        self.scalars.append(
            {k: float(v) for k, v in metrics.items() if k not in skip and np.ndim(v) == 0}
        )
        self.counters = {k: int(metrics[k]) for k in self.COUNTERS if k in metrics}

    def record(self) -> dict:
        n = self.episodes
        out: dict = {"episodes": int(n)}
        if n > 0:
            out["return_mean"] = self.return_sum / n
            out["length_mean"] = self.length_sum / n
            out["achievements"] = {k: float(c / n) for k, c in zip(self.names, self.counts)}
        if self.losses:
            out["loss"] = {k: float(np.mean([d[k] for d in self.losses])) for k in self.losses[0]}
        out.update(self.counters)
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
    # the horizon the schedules anneal over is the config's: a run extended past the
    # total it was checkpointed with (scalar resume --total-frames) follows the new one
    return restored.replace(runner=state.runner, horizon=state.horizon), int(meta["update"])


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
    return train_baseline_seeds([(cfg, run)], [sinks], progress, resume)[0]


def train_baseline_seeds(
    runs: Sequence[tuple[BaselineRunConfig, RunDir]],
    sinks: Sequence[Sequence[Sink]] | None = None,
    progress: Callable[[dict], None] | None = None,
    resume: bool = False,
    devices: int | None = None,
) -> list[dict]:
    """Train several seeds of one config in one program: their states are stacked and
    every update is ``learner.update_seeds`` (a vmap), so a GPU runs them side by side.
    Each seed keeps its own run directory, records, checkpoints and curves, as if it
    had trained alone; ``progress`` receives seed 0's records. One run is the plain
    loop (``learner.update``), with its envs split over ``devices`` accelerators
    (None or 0: all of them; ``scalar.rl.devices``) where there are several."""
    cfgs = [cfg for cfg, _ in runs]
    base = cfgs[0]
    if any(replace(c, seed=base.seed) != base for c in cfgs):
        raise ValueError("seeds trained in one program must share everything but the seed")
    sinks = list(sinks) if sinks is not None else [()] * len(runs)
    algorithm = base.algorithm
    env = CraftaxEnv(base.env)
    learner = algorithm.make_learner(env, base.config, base.frames)
    derived = learner.derived
    tracks = [_Track(cfg, run, s, learner, env) for (cfg, run), s in zip(runs, sinks)]
    try:
        states = []
        for track in tracks:
            state = learner.init(jax.random.PRNGKey(track.cfg.seed))
            states.append(track.start(state, resume))
        first_update = tracks[0].update
        if any(t.update != first_update for t in tracks):
            raise ValueError("the seeds' latest checkpoints are at different updates")
        if len(tracks) == 1 and device_count(devices) > 1:
            states = [learner.place(states[0], devices)]
    except Exception as err:
        for track in tracks:
            track.run.set_status("failed", error=f"{type(err).__name__}: {err}")
        raise
    single = len(tracks) == 1
    state = states[0] if single else jax.tree.map(lambda *x: jnp.stack(x), *states)
    seed_state = (lambda k: state) if single else (lambda k: _pick(state, k))
    per_call = auto_updates_per_call(base.updates_per_call)
    for track in tracks:
        track.per_call = per_call
    if per_call == 1:
        step = learner.update if single else learner.update_seeds
    else:
        many = learner.updates(per_call, seeds=not single)
    update = first_update
    try:
        while update < derived.num_updates:
            start = update
            t0 = time.perf_counter()
            if per_call == 1:
                state, metrics = step(state)
                count, update = 1, start + 1
            else:
                # the first call compiles and runs one update, so compile_s stays that
                count = 1 if start == first_update else per_call
                count = min(count, *(track.updates_to_stop(start) for track in tracks))
                state, metrics = many(state, jnp.int32(count))
                update = start + count
            metrics = jax.device_get(metrics)
            if per_call == 1:  # the shape a multi-update call returns: (count, ...)
                metrics = jax.tree.map(lambda x: np.expand_dims(x, 0 if single else 1), metrics)
            t1 = time.perf_counter()
            for track in tracks:  # the first call's wall time is the compile's, for all
                track.compiled()
            for j in range(count):
                now = t0 + (t1 - t0) * (j + 1) / count  # the call's time, spread evenly
                for k, track in enumerate(tracks):
                    m = jax.tree.map(lambda x, k=k, j=j: x[j] if single else x[k, j], metrics)
                    record = track.after_update(start + 1 + j, m, lambda k=k: seed_state(k), now)
                    if record is not None and progress and k == 0:
                        progress(record)
    except KeyboardInterrupt:
        for k, track in enumerate(tracks):
            track.checkpoint(seed_state(k), update)
            track.status("interrupted")
        raise
    except Exception as err:
        for track in tracks:
            track.status("failed", error=f"{type(err).__name__}: {err}")
        raise
    for k, track in enumerate(tracks):
        track.finish(seed_state(k))
    return [track.record for track in tracks]


def _pick(stacked, k: int):
    return jax.tree.map(lambda x: x[k], stacked)


class _Track:
    """One seed's side of the host loop: records, checkpoints, curves and status."""

    def __init__(self, cfg: BaselineRunConfig, run: RunDir, sinks, learner, env):
        self.cfg, self.run, self.sinks, self.learner = cfg, run, sinks, learner
        self.derived = learner.derived
        self.acc = MetricsAccumulator([n.lower() for n in env.registry.achievements])
        self.record: dict = {}
        self.update = 0
        self.compile_s = None
        self.prior_wall = 0.0
        self.per_call = 1

    def start(self, state, resume: bool):
        run, derived = self.run, self.derived
        first_update = 0
        if resume:
            state, first_update = _resume_point(run, state)
            run.truncate_metrics(first_update)
            self.prior_wall = float(run.status.get("wall_time_s", 0.0))
        self.update = first_update
        self.frames = self.last_frames = first_update * derived.frames_per_update
        self.start_time = self.last_time = time.perf_counter()
        self.curves = Curves(run, self.cfg.eval_every, resume, self.frames)
        if self.curves.on:
            if resume:
                run.truncate_evals(self.frames)
            algorithm, learner = self.cfg.algorithm, self.learner
            self.curves.evaluator = Evaluator(
                self.cfg.env,
                lambda params: algorithm.make_policy(learner.network_config, params),
                algorithm.name,
                self.cfg.eval_episodes,
            )
        self.first_update = first_update
        self.eval_s_before = self.curves.eval_s  # evaluations of earlier sessions
        return state

    def compiled(self) -> None:
        if self.compile_s is None:
            self.compile_s = time.perf_counter() - self.start_time

    def wall(self) -> float:
        return self.prior_wall + time.perf_counter() - self.start_time

    def updates_to_stop(self, update: int) -> int:
        """Updates from ``update`` to the next one whose state the host needs (a
        checkpoint, a curve point, the last update): where a multi-update call ends."""
        cfg, derived = self.cfg, self.derived
        stops = [derived.num_updates - update, cfg.checkpoint_every - update % cfg.checkpoint_every]
        if self.curves.on:
            due = -(-self.curves.next // derived.frames_per_update)  # first update at or past
            stops.append(max(1, due - update))
        return max(1, min(stops))

    def after_update(
        self, update: int, metrics: dict, state_of, now: float | None = None
    ) -> dict | None:
        """Book one update (``now``: when it finished); returns its record when logged."""
        cfg, derived = self.cfg, self.derived
        check_finite(metrics, update)
        self.update = update
        self.acc.add(metrics)
        self.frames = frames = update * derived.frames_per_update
        record = None
        last = update == derived.num_updates
        if update % cfg.log_every == 0 or last:
            now = time.perf_counter() if now is None else now
            record = {
                "update": update,
                "frames": frames,
                "total_frames": derived.total_frames,
                "sps": (frames - self.last_frames) / max(now - self.last_time, 1e-9),
                "elapsed_s": self.prior_wall + now - self.start_time,
                **self.acc.record(),
            }
            self.last_time, self.last_frames = now, frames
            self.acc.reset()
            for sink in self.sinks:
                sink.write(record)
            self.record = record
        curves = self.curves
        if curves.due(frames) or (curves.on and last):
            params = state_of().params
            point = curves.evaluate(params, frames, self.wall(), headline=crafter_score)
            self.last_time += point["eval_s"]  # training SPS leaves the evaluation out
        if update % cfg.checkpoint_every == 0 and not last:
            self.checkpoint(state_of(), update)
            self.status("running")
        return record

    def checkpoint(self, state, update: int) -> None:
        cfg, learner = self.cfg, self.learner
        meta = {
            "algo": cfg.algorithm.name,
            "network": learner.network_config.to_dict(),
            "env": cfg.env.to_dict(),
            "frames": update * self.derived.frames_per_update,
            "update": update,
        }
        write_checkpoint(
            self.run.checkpoint_path(update),
            {"state": state_dict(state.replace(runner=None))},
            meta,
        )
        self.run.prune_checkpoints(cfg.keep_checkpoints)

    def status(self, state_name: str, **fields) -> None:
        self.run.set_status(
            state_name,
            frames=self.frames,
            update=self.update,
            total_frames=self.derived.total_frames,
            wall_time_s=self.wall(),
            compile_s=self.compile_s,
            **self.curves.status(),
            **fields,
        )

    def finish(self, state) -> None:
        derived = self.derived
        self.checkpoint(state, derived.num_updates)
        train_s = time.perf_counter() - self.start_time - (self.compile_s or 0.0)
        train_s -= self.curves.eval_s - self.eval_s_before
        steady = (derived.num_updates - self.first_update - 1) * derived.frames_per_update
        self.status(
            "finished",
            compilations=self.learner.trace_count,
            updates_per_call=self.per_call,
            sps_after_compile=steady / train_s if train_s > 0 and steady > 0 else None,
        )
