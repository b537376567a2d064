"""Evaluation protocol: fresh episodes run to their end, per-achievement success rates.

Every episode starts in a fresh world and runs until the game ends (death, timeout)
or an optional step cap; finished envs are frozen, never reset, so each env
contributes exactly one episode. Rates come with binomial standard errors; how the
episodes ended (death by cause, timeout, still running) comes with them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.rl.algorithm import Policy, stateless
from scalar.symbolic.endings import episode_ends


def start_end(episodes: int, dim: int):
    """The evaluation carry's record of each episode's end: (z after its last step,
    asleep in that step)."""
    return jnp.zeros((episodes, dim), jnp.float32), jnp.zeros((episodes,), bool)


def track_end(end, ending, z_next, asleep):
    """``end`` with the episodes ``ending`` this step replaced by this step's z and sleep."""
    z_end, asleep_end = end
    return (
        jnp.where(ending[:, None], z_next, z_end),
        jnp.where(ending, asleep, asleep_end),
    )


@dataclass
class EvalResult:
    policy: str
    env: str
    episodes: int
    return_mean: float
    length_mean: float
    length_se: float
    truncated: int
    """Episodes still running when the step cap was hit (counted as they stood)."""
    steps: int
    achievements: dict[str, dict[str, float]] = field(default_factory=dict)
    recipes: dict | None = None
    """The changed recipes the episodes ran under (None: the game's)."""
    ends: dict[str, int] = field(default_factory=dict)
    """How the episodes ended: ``death (CAUSE)``, ``timeout``, ``running`` (at the cap)."""
    deaths: dict = field(default_factory=dict)
    """The deaths: count, share asleep, mean length and needs at death."""

    def to_dict(self) -> dict:
        return asdict(self)


def rate_with_se(successes: float, n: int) -> dict[str, float]:
    p = successes / n if n else 0.0
    return {"rate": p, "se": math.sqrt(p * (1 - p) / n) if n else 0.0}


def crafter_score(result: dict) -> float:
    """Crafter's score: the geometric mean of the achievement success rates, in %
    (exp(mean(ln(1 + s))) - 1), from an evaluation dict."""
    rates = [100.0 * a["rate"] for a in result["achievements"].values()]
    return float(np.exp(np.mean(np.log1p(rates))) - 1.0) if rates else 0.0


def random_policy(num_actions: int) -> Policy:
    def act(key, obs):
        return jax.random.randint(key, (obs.shape[0],), 0, num_actions)

    return stateless(act)


def run_chunks(run, carry, key, cap: int, chunk: int, alive_of, progress=None):
    """Call the jitted ``run(carry, key, first_step, cap)`` (``chunk`` steps each) until
    no episode is alive or ``cap`` steps have run; returns (carry, steps run).

    Step ``t`` draws its randomness from ``fold_in(key, t)`` and no episode acts past
    ``cap`` steps (both data of the program), so the result is the same for any
    ``chunk``: chunking only sets how often the host looks."""
    episodes = int(alive_of(carry).shape[0])
    steps = 0
    while steps < cap:
        carry = run(carry, key, jnp.int32(steps), jnp.int32(cap))
        steps += chunk
        alive = int(np.asarray(alive_of(carry)).sum())
        if progress:
            progress(episodes - alive, episodes, steps)
        if alive == 0:
            break
    return carry, steps


class Evaluator:
    """Fresh-episode evaluation compiled once, for a policy whose parameters change
    (the curves during training): ``evaluator(params, seed)`` is an EvalResult.

    ``policy_of(params)`` builds the Policy; it is traced with ``params`` as an
    argument, so new parameters never recompile.
    """

    def __init__(
        self,
        env_config: EnvConfig,
        policy_of: Callable[[Any], Policy],
        policy_name: str,
        episodes: int = 256,
        max_steps: int | None = None,
        chunk: int = 200,
    ):
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        self.env_config, self.policy_name = env_config, policy_name
        self.episodes, self.chunk = episodes, chunk
        self.env = env = CraftaxEnv(env_config)
        self.cap = max_steps or env.max_timesteps
        self._policy_of = policy_of

        def one(policy, cap, carry, key):
            (obs, states, alive, length, ret, ach, end), memory = carry
            act_key, step_key = jax.random.split(key)
            actions, memory = policy.act(act_key, obs, memory)
            keys = jax.random.split(step_key, obs.shape[0])
            base, nstates, reward, done = jax.vmap(env.step)(keys, states, actions)
            seen = jax.vmap(env.observe)(base, nstates)
            acting = alive & (length < cap)  # an episode past the step cap is frozen
            ach = jnp.where(acting[:, None], jax.vmap(env.achievements)(nstates), ach)
            end = track_end(end, acting & done, seen.z, states.is_sleeping)
            length = length + acting
            ret = ret + acting * reward
            alive = alive & ~(acting & done)
            return ((seen.obs, nstates, alive, length, ret, ach, end), memory), None

        def run(params, carry, key, first, cap):
            policy = policy_of(params)
            step = lambda c, t: one(policy, cap, c, jax.random.fold_in(key, t))  # noqa: E731
            return jax.lax.scan(step, carry, first + jnp.arange(chunk))[0]

        def start(params, key):
            base, states = jax.vmap(env.reset)(jax.random.split(key, episodes))
            obs = jax.vmap(env.observe)(base, states).obs
            n_ach = len(env.registry.achievements)
            carry = (
                obs,
                states,
                jnp.ones((episodes,), bool),
                jnp.zeros((episodes,), jnp.int32),
                jnp.zeros((episodes,), jnp.float32),
                jnp.zeros((episodes, n_ach), bool),
                start_end(episodes, env.registry.size),
            )
            return carry, policy_of(params).init(episodes)

        self._run, self._start = jax.jit(run), jax.jit(start)

    def __call__(self, params, seed: int = 0, progress=None) -> EvalResult:
        """Run ``episodes`` fresh episodes to their end; ``progress(done, total, steps)``."""
        key, reset_key = jax.random.split(jax.random.PRNGKey(seed))
        carry = self._start(params, reset_key)
        run = lambda c, k, t, cap: self._run(params, c, k, t, cap)  # noqa: E731
        carry, steps = run_chunks(
            run, carry, key, self.cap, self.chunk, lambda c: c[0][2], progress
        )
        _, _, alive, length, ret, ach, (z_end, asleep) = jax.device_get(carry[0])
        counts, episodes, env_config = ach.sum(0), self.episodes, self.env_config
        return EvalResult(
            policy=self.policy_name,
            env=env_config.name,
            recipes=env_config.recipes.to_dict() if env_config.changed_recipes else None,
            episodes=episodes,
            return_mean=float(ret.mean()),
            length_mean=float(length.mean()),
            length_se=float(length.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else 0.0,
            truncated=int(alive.sum()),
            steps=int(min(steps, self.cap)),
            achievements={
                name.lower(): rate_with_se(float(c), episodes)
                for name, c in zip(self.env.registry.achievements, counts)
            },
            **episode_ends(self.env.registry, z_end, ~alive, asleep, length),
        )


def evaluate(
    env_config: EnvConfig,
    policy: Policy,
    policy_name: str,
    episodes: int = 256,
    seed: int = 0,
    max_steps: int | None = None,
    chunk: int = 200,
    progress: Callable[[int, int, int], None] | None = None,
) -> EvalResult:
    """Run ``episodes`` fresh episodes of a fixed policy (the random one) to their end.

    The policy's carry (a recurrent state) starts from ``policy.init`` and follows each
    episode; every env plays exactly one episode, so it never needs a reset.
    """
    evaluator = Evaluator(env_config, lambda _: policy, policy_name, episodes, max_steps, chunk)
    return evaluator((), seed, progress)
