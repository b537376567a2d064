"""Evaluation of a SCALAR run: the whole goal plan from fresh worlds, no frontier restores.

Each env plays one episode (later episodes are ignored). Reported: goal success,
per-step success (completed among episodes that reached the step), every
achievement rate with its standard error, episode length, and how the episodes
ended (success, death by cause, timeout; :mod:`scalar.symbolic.endings`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from scalar.algos.scalar.chain import ChainEnv, PlanArrays
from scalar.algos.scalar.library import Library
from scalar.algos.scalar.network import make_skill_net
from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.envs.vec import VecEnv
from scalar.experiments.evaluate import rate_with_se, run_chunks, start_end, track_end
from scalar.planner import plan as make_plan
from scalar.skills import parse_kb
from scalar.skills.compile import compile_skills, skill_index
from scalar.symbolic.endings import episode_ends


class ScalarEvaluator:
    """A SCALAR library's goal plan from fresh worlds, compiled once: the network,
    episode count and plan bound are fixed; parameters, skill table and plan are data
    (the curves during training call it with each new state)."""

    def __init__(
        self,
        env_config: EnvConfig,
        net,
        max_plan: int,
        episodes: int = 256,
        max_steps: int | None = None,
        chunk: int = 200,
    ):
        self.env_config, self.net, self.max_plan = env_config, net, max_plan
        self.episodes, self.chunk = episodes, chunk
        self.env = env = CraftaxEnv(env_config)
        self.cap = max_steps or env.max_timesteps
        # one episode per env, so the worlds of resets are never played: make them cheap
        chain = ChainEnv(VecEnv(env, episodes, reset_ratio=episodes, reset_reserve=0), max_plan)

        def one(params, table, plan, cap, carry, key):
            (state, memory), alive, max_ptr, success, length, ach, end = carry
            act_key, step_key = jax.random.split(key)
            skill = chain.active_skill(state, plan)
            logits, _, out = net.act(params, memory, state.vec.obs, skill)
            actions = jax.random.categorical(act_key, logits)
            state_next, info, z_next = chain.step_observed(
                step_key, state, actions, table, plan, jnp.float32(0.0)
            )
            memory = net.advance(memory, out, info.done)
            acting = alive & (length < cap)  # an episode past the step cap is frozen
            max_ptr = jnp.where(
                acting, jnp.maximum(max_ptr, jnp.minimum(state.pointer, plan.length)), max_ptr
            )
            success = success | (acting & info.success)
            length = length + acting
            # the episode's achievements so far (the step's, before any reset)
            ach = jnp.where(acting[:, None], info.achievements, ach)
            end = track_end(end, acting & info.done, z_next, state.vec.env_state.is_sleeping)
            alive = alive & ~(acting & info.done)
            return ((state_next, memory), alive, max_ptr, success, length, ach, end), None

        def run(params, table, plan, carry, key, first, cap):
            def step(c, t):
                return one(params, table, plan, cap, c, jax.random.fold_in(key, t))

            return jax.lax.scan(step, carry, first + jnp.arange(chunk))[0]

        def start(table, plan, key):
            state = chain.reset(key, table, plan)
            n_ach = len(env.registry.achievements)
            return (
                (state, net.empty_memory(episodes)),
                jnp.ones(episodes, bool),
                jnp.zeros(episodes, jnp.int32),
                jnp.zeros(episodes, bool),
                jnp.zeros(episodes, jnp.int32),
                jnp.zeros((episodes, n_ach), bool),
                start_end(episodes, env.registry.size),
            )

        self._run, self._start = jax.jit(run), jax.jit(start)

    def __call__(self, params, table, plan: PlanArrays, steps, seed: int = 0, progress=None):
        """The evaluation dict (goal and per-step success, achievements) of ``steps``,
        the plan's (skill, n) steps that ``plan`` encodes."""
        episodes, env_config, env = self.episodes, self.env_config, self.env
        key, reset_key = jax.random.split(jax.random.PRNGKey(seed))
        carry = self._start(table, plan, reset_key)
        run = lambda c, k, t, cap: self._run(params, table, plan, c, k, t, cap)  # noqa: E731
        carry, _ = run_chunks(run, carry, key, self.cap, self.chunk, lambda c: c[1], progress)
        # a still-running episode counts what it achieved by its last step within the cap
        _, alive, max_ptr, success, length, ach, (z_end, asleep) = jax.device_get(carry)
        reached = np.maximum(max_ptr, np.where(success, len(steps), 0))
        per_step = {}
        for j, s in enumerate(steps):
            got_there = reached >= j
            completed = (reached > j) | (success if j == len(steps) - 1 else False)
            n = int(got_there.sum())
            per_step[f"{j + 1}. {s.skill}({s.n})"] = {
                **rate_with_se(float((completed & got_there).sum()), n),
                "episodes": n,
            }
        return {
            "policy": "scalar" if self.net.kind == "fc" else f"scalar-{self.net.kind}",
            "env": env_config.name,
            "recipes": env_config.recipes.to_dict() if env_config.changed_recipes else None,
            "episodes": episodes,
            "goal_success": rate_with_se(float(success.sum()), episodes),
            "plan": [f"{s.skill}({s.n})" for s in steps],
            "step_success": per_step,
            "length_mean": float(length.mean()),
            "length_se": float(length.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else 0.0,
            "truncated": int(alive.sum()),
            "achievements": {
                name.lower(): rate_with_se(float(c), episodes)
                for name, c in zip(env.registry.achievements, ach.sum(0))
            },
            **episode_ends(env.registry, z_end, ~alive, asleep, length, success),
        }


def evaluate_scalar(
    library: Library,
    env_config: EnvConfig,
    goal: str,
    max_plan: int,
    episodes: int = 256,
    seed: int = 0,
    max_steps: int | None = None,
    chunk: int = 200,
    progress: Callable[[int, int, int], None] | None = None,
    merge_ephemeral: bool = False,
) -> dict:
    """Evaluate a saved library's goal plan (planned from its KB as trained, with
    ephemeral substitution where the run trained with it)."""
    net = make_skill_net(library.moe, library.backbone)
    evaluator = ScalarEvaluator(env_config, net, max_plan, episodes, max_steps, chunk)
    kb = parse_kb(library.kb)
    steps = make_plan(kb, goal, merge_ephemeral=merge_ephemeral).steps
    ids = skill_index(kb.skills)
    table = compile_skills(kb.skills, evaluator.env.registry, max_skills=library.moe.max_skills)
    plan = PlanArrays.build([(ids[s.skill], s.n) for s in steps], max_plan)
    result = evaluator(library.params, table, plan, steps, seed, progress)
    last = {r.skill: r for r in library.records}  # the latest training of each skill
    ungraduated = {
        s.skill: last[s.skill].success_rate
        for s in steps
        if s.skill in last and not last[s.skill].graduated
    }
    head = {**{k: result[k] for k in ("policy", "env", "recipes")}, "goal": goal}
    return head | result | {"ungraduated": ungraduated}
