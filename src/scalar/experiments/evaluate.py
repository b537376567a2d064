"""Evaluation protocol: fresh episodes run to their end, per-achievement success rates.

Every episode starts in a fresh world and runs until the game ends (death, timeout)
or an optional step cap; finished envs are frozen, never reset, so each env
contributes exactly one episode. Rates come with binomial standard errors.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from scalar.envs.craftax import CraftaxEnv, EnvConfig
from scalar.rl.algorithm import Policy, stateless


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

    def to_dict(self) -> dict:
        return asdict(self)


def rate_with_se(successes: float, n: int) -> dict[str, float]:
    p = successes / n if n else 0.0
    return {"rate": p, "se": math.sqrt(p * (1 - p) / n) if n else 0.0}


def random_policy(num_actions: int) -> Policy:
    def act(key, obs):
        return jax.random.randint(key, (obs.shape[0],), 0, num_actions)

    return stateless(act)


def _make_chunk(env: CraftaxEnv, policy: Policy, chunk: int):
    def one(carry, key):
        (obs, states, alive, length, ret, ach), memory = carry
        act_key, step_key = jax.random.split(key)
        actions, memory = policy.act(act_key, obs, memory)
        keys = jax.random.split(step_key, obs.shape[0])
        base, nstates, reward, done = jax.vmap(env.step)(keys, states, actions)
        seen = jax.vmap(env.observe)(base, nstates)
        live = alive[:, None]
        ach = jnp.where(live, jax.vmap(env.achievements)(nstates), ach)
        length = length + alive
        ret = ret + alive * reward
        return ((seen.obs, nstates, alive & ~done, length, ret, ach), memory), None

    @jax.jit
    def run(carry, key):
        carry, _ = jax.lax.scan(one, carry, jax.random.split(key, chunk))
        return carry

    return run


def run_chunks(run, carry, key, cap: int, chunk: int, alive_of, progress=None):
    """Call the jitted ``run(carry, key)`` (``chunk`` steps each) until no episode is
    alive or ``cap`` steps have run; returns (carry, steps run)."""
    episodes = int(alive_of(carry).shape[0])
    steps = 0
    while steps < cap:
        key, chunk_key = jax.random.split(key)
        carry = run(carry, chunk_key)
        steps += chunk
        alive = int(np.asarray(alive_of(carry)).sum())
        if progress:
            progress(episodes - alive, episodes, steps)
        if alive == 0:
            break
    return carry, steps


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
    """Run ``episodes`` fresh episodes to their end; ``progress(done, total, steps)``.

    The policy's carry (a recurrent state) starts from ``policy.init`` and follows each
    episode; every env plays exactly one episode, so it never needs a reset.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env = CraftaxEnv(env_config)
    cap = max_steps or env.max_timesteps
    key = jax.random.PRNGKey(seed)
    key, reset_key = jax.random.split(key)
    base, states = jax.vmap(env.reset)(jax.random.split(reset_key, episodes))
    states = jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), states)
    obs = jax.vmap(env.observe)(base, states).obs
    n_ach = len(env.registry.achievements)
    carry = (
        obs,
        states,
        jnp.ones((episodes,), bool),
        jnp.zeros((episodes,), jnp.int32),
        jnp.zeros((episodes,), jnp.float32),
        jnp.zeros((episodes, n_ach), bool),
    )
    run = _make_chunk(env, policy, chunk)
    carry = (carry, policy.init(episodes))
    carry, steps = run_chunks(run, carry, key, cap, chunk, lambda c: c[0][2], progress)
    _, _, alive, length, ret, ach = jax.device_get(carry[0])
    length = np.minimum(length, cap)
    counts = ach.sum(0)
    return EvalResult(
        policy=policy_name,
        env=env_config.name,
        recipes=env_config.recipes.to_dict() if env_config.changed_recipes else None,
        episodes=episodes,
        return_mean=float(ret.mean()),
        length_mean=float(length.mean()),
        length_se=float(length.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else 0.0,
        truncated=int(alive.sum()),
        steps=int(steps),
        achievements={
            name.lower(): rate_with_se(float(c), episodes)
            for name, c in zip(env.registry.achievements, counts)
        },
    )
