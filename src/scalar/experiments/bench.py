"""Throughput benchmark: raw Craftax vs our wrapped env vs PPO-FC training, one process.

Each variant is compiled first, then the variants are timed in interleaved rounds
and the median steps-per-second is reported, so that ratios compare like with like
on the same machine at the same moment.

Variants (all at the same number of envs):
  raw         vmapped Craftax ``step_env``, no resets
  raw_reset   raw plus optimistic resets (the Craftax_Baselines way of driving it)
  wrapped     our VecEnv: resets from its reserve + symbolic z + nearest-instance offsets
  ALGO        one full update of each registered baseline asked for (rollout + GAE +
              epochs), frames per second; ``ppo-fc`` by default
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.envs.vec import VecEnv, merge_resets
from scalar.experiments.cpu_meter import CpuMeter, CpuShare, disturbed_note, summarize
from scalar.rl.config import PPOConfig

ENV_VARIANTS = ("raw", "raw_reset", "wrapped")


def baseline_learner(name: str, env: CraftaxEnv, num_envs: int, steps: int, hidden: int):
    """A registered baseline at the bench's sizes (paper preset otherwise)."""
    from scalar.algos import get_algorithm

    algorithm = get_algorithm(name)
    config = algorithm.preset("paper", num_envs=num_envs, num_steps=steps, hidden=hidden)
    return algorithm.make_learner(env, config, 10**12)


@dataclass
class BenchResult:
    env: str
    num_envs: int
    hidden: int
    steps: int
    sps: dict[str, float]
    rounds: dict[str, list[float]] = field(default_factory=dict)
    """Each variant's rate in every timed round (``sps`` holds their medians)."""
    cpu: list[CpuShare | None] = field(default_factory=list)
    """What the rest of the machine did during each round (None: not measurable)."""

    @property
    def cpu_note(self) -> str | None:
        return disturbed_note(self.cpu)

    @property
    def ratios(self) -> dict[str, float]:
        s = self.sps
        out = {}
        if "wrapped" in s:
            out["wrapped/raw_reset"] = s["wrapped"] / s["raw_reset"]
            out["wrapped/raw"] = s["wrapped"] / s["raw"]
        for name in s:
            if name not in ENV_VARIANTS:
                out[f"{name}/raw_reset"] = s[name] / s["raw_reset"]
                out[f"{name}/raw"] = s[name] / s["raw"]
        return out

    def to_dict(self) -> dict:
        return {
            "env": self.env,
            "num_envs": self.num_envs,
            "hidden": self.hidden,
            "steps_per_call": self.steps,
            "sps": self.sps,
            "ratios": self.ratios,
            "rounds": self.rounds,
            "cpu": summarize(self.cpu),
            "cpu_note": self.cpu_note,
            "device": jax.devices()[0].device_kind,
        }


def _env_runner(env: CraftaxEnv, vec: VecEnv, steps: int, kind: str):
    n = vec.num_envs

    def raw(key, state, actions):
        obs, state, reward, done = jax.vmap(env.step)(jax.random.split(key, n), state, actions)
        return state, (obs.sum() + reward.sum(), done)

    def raw_reset(key, state, actions):
        k1, k2 = jax.random.split(key)
        obs, state, reward, done = jax.vmap(env.step)(jax.random.split(k1, n), state, actions)
        pool_obs, pool = jax.vmap(env.reset)(jax.random.split(k2, vec.num_resets))
        pool = jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), pool)
        state, obs = merge_resets(done, (state, obs), (pool, pool_obs), vec.num_resets)
        return state, (obs.sum() + reward.sum(), done)

    def wrapped(key, vstate, actions):
        vstate, info = vec.step(key, vstate, actions)
        return vstate, (vstate.obs.sum() + info.reward.sum(), info.done)

    step_fn = {"raw": raw, "raw_reset": raw_reset, "wrapped": wrapped}[kind]

    @jax.jit
    def run(state, key):
        def body(state, k):
            ka, ks = jax.random.split(k)
            actions = jax.random.randint(ka, (n,), 0, env.num_actions)
            state, out = step_fn(ks, state, actions)
            return state, out[0]

        state, out = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, out.sum()

    return run


def run_bench(
    env_name: str = "classic",
    num_envs: int = 1024,
    hidden: int = 512,
    steps: int = 32,
    rounds: int = 5,
    algos: tuple[str, ...] = ("ppo-fc",),
    log: Callable[[str], None] = lambda _: None,
) -> BenchResult:
    """Measure the four variants at one env count; see the module docstring."""
    env = CraftaxEnv(EnvConfig(name=env_name))
    vec = VecEnv(env, num_envs)
    key = jax.random.PRNGKey(0)
    vstate = vec.reset(key)
    states = {"raw": vstate.env_state, "raw_reset": vstate.env_state, "wrapped": vstate}
    runners = {k: _env_runner(env, vec, steps, k) for k in states}
    timed: dict[str, Callable[[], int]] = {}

    for kind, runner in runners.items():

        def call(kind=kind, runner=runner):
            nonlocal key
            key, sub = jax.random.split(key)
            states[kind], out = runner(states[kind], sub)
            jax.block_until_ready(out)
            return steps * num_envs

        timed[kind] = call

    for name in algos:
        learner = baseline_learner(name, env, num_envs, steps, hidden)
        lstate = {"state": learner.init(key)}

        def call_learner(learner=learner, lstate=lstate):
            lstate["state"], metrics = learner.update(lstate["state"])
            jax.block_until_ready(metrics)
            return learner.derived.frames_per_update

        timed[name] = call_learner

    samples, cpu = timed_rounds(timed, rounds, log, warm_label="compiled")
    sps = {k: statistics.median(v) for k, v in samples.items()}
    return BenchResult(env_name, num_envs, hidden, steps, sps, samples, cpu)


def timed_rounds(
    timed: dict[str, Callable[[], int]],
    rounds: int,
    log: Callable[[str], None],
    warm_label: str = "compiled/warmed",
) -> tuple[dict[str, list[float]], list[CpuShare | None]]:
    """Each callable (returning the frames it ran) once to compile and warm it, then
    ``rounds`` interleaved rounds of all of them: their rates per round, and what the
    rest of the machine took during each round."""
    for name, fn in timed.items():
        t0 = time.perf_counter()
        fn()
        log(f"{warm_label} {name} in {time.perf_counter() - t0:.1f}s")
    meter = CpuMeter()
    samples: dict[str, list[float]] = {n: [] for n in timed}
    cpu: list[CpuShare | None] = []
    for r in range(rounds):
        mark = meter.start()
        for name, fn in timed.items():
            t0 = time.perf_counter()
            frames = fn()
            samples[name].append(frames / (time.perf_counter() - t0))
        share = meter.stop(mark)
        cpu.append(share)
        busy = "" if share is None else f"  (stolen {share.steal:.0%}, others {share.others:.0%})"
        rates = ", ".join(f"{n} {v[-1]:,.0f}" for n, v in samples.items())
        log(f"round {r + 1}/{rounds}: {rates}{busy}")
    return samples, cpu


def _never_done_table(registry, count: int, max_skills: int):
    """``count`` distinct skills whose termination (wood >= 1000) can never hold."""
    from scalar.skills.compile import compile_skills
    from scalar.skills.schema import SkillSpec

    specs = [
        SkillSpec.model_validate(
            {
                "skill_name": f"Bench Skill {i}",
                "description": "benchmark skill that never terminates",
                "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
            }
        )
        for i in range(count)
    ]
    return compile_skills(specs, registry, max_skills=max_skills)


def scalar_variant(skills: int, train_experts: str) -> str:
    """A SCALAR bench variant's name: ``16`` (the plan's experts trained), ``16-target``."""
    return str(skills) if train_experts == "plan" else f"{skills}-{train_experts}"


def run_scalar_bench(
    env_name: str = "classic",
    num_envs: int = 1024,
    hidden: int = 512,
    steps: int = 32,
    skill_counts: tuple[int, ...] = (1, 4, 8, 16),
    rounds: int = 3,
    log: Callable[[str], None] = lambda _: None,
    train_experts: tuple[str, ...] = ("plan",),
) -> dict:
    """SCALAR training SPS / PPO-FC training SPS, envs spread evenly over k skills.

    Each env is pinned to skill ``env_index % k`` (plans of k never-finishing
    skills), so the routing sees exactly k experts per batch. Each k gets a learner
    whose routing bound is k, as a run whose goal plan has k distinct skills would;
    with several ``train_experts`` rules, one learner per rule (named ``k`` for
    ``plan``, ``k-target`` for ``target``), all timed in the same rounds.
    """
    from scalar.algos.scalar.chain import PlanArrays
    from scalar.algos.scalar.learner import ScalarConfig, ScalarLearner

    env = CraftaxEnv(EnvConfig(name=env_name))
    ppo_cfg = PPOConfig(num_envs=num_envs, num_steps=steps, hidden=hidden)
    max_plan = max(skill_counts)
    max_skills = max(32, max_plan)
    key = jax.random.PRNGKey(0)
    ppo = baseline_learner("ppo-fc", env, num_envs, steps, hidden)
    table = _never_done_table(env.registry, max_plan, max_skills)
    states: dict = {"ppo": ppo.init(key)}
    learners: dict = {"ppo": ppo}
    for k in skill_counts:
        for rule in train_experts:
            name = scalar_variant(k, rule)
            cfg_k = ScalarConfig(
                max_skills=max_skills, max_plan=max_plan, max_active=k, train_experts=rule
            )
            learners[name] = ScalarLearner(env, ppo_cfg, cfg_k, frames_per_skill=10**12)
            plan = PlanArrays.build([(i, 1000) for i in range(k)], max_plan)
            s = learners[name].init(key, table, plan, reset_prob=0.9)
            pinned = jnp.arange(num_envs, dtype=jnp.int32) % k
            states[name] = s.replace(chain=s.chain.replace(pointer=pinned))

    def call(name):
        learner = learners[name]
        states[name], metrics = learner.update(states[name])
        jax.block_until_ready(metrics)
        return learner.derived.frames_per_update

    names = list(learners)
    timed = {name: (lambda name=name: call(name)) for name in names}
    samples, cpu = timed_rounds(timed, rounds, log)
    sps = {n: statistics.median(v) for n, v in samples.items()}
    variants = [n for n in names if n != "ppo"]
    per_round = {
        f"scalar_{n}/ppo": [a / b for a, b in zip(samples[n], samples["ppo"], strict=True)]
        for n in variants
    }
    return {
        "env": env_name,
        "num_envs": num_envs,
        "hidden": hidden,
        "steps_per_call": steps,
        "train_experts": list(train_experts),
        "compilations": {n: learners[n].trace_count for n in variants},
        "sps": sps,
        "ratios": {f"scalar_{n}/ppo": sps[n] / sps["ppo"] for n in variants},
        "ratio_per_round": per_round,
        "median_ratio_per_round": {k: statistics.median(v) for k, v in per_round.items()},
        "rounds": samples,
        "cpu": summarize(cpu),
        "cpu_note": disturbed_note(cpu),
        "device": jax.devices()[0].device_kind,
    }
