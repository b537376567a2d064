"""Checks every LLM-written skill passes before it is used (paper Appendix D.2, "LLM Integration").

The paper verifies generated reward code for syntax, JAX compatibility and logical
consistency. Our skills are data, so the same three checks read: the spec parses and
names only real factors; it compiles into a SkillTable and ``jax.jit(jax.vmap(...))`` of
``skill_done`` and ``skill_reward`` runs on a batch of real env states; and it is not
already done in a fresh world, with finite rewards on every sampled step. A failure
raises :class:`SkillCheckError` with text meant for the model, so it can repair it.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from scalar.skills.compile import SkillTable, compile_skills, skill_done, skill_reward
from scalar.skills.kb import skill_problems
from scalar.skills.schema import SkillSpec, termination_of
from scalar.symbolic.registry import FactorRegistry

PROBE_ENVS = 8
"""Fresh worlds sampled per pipeline run."""

PROBE_STEPS = 16
"""Random actions taken in each of them, giving PROBE_ENVS * PROBE_STEPS transitions."""

PROBE_N = 1
"""Count parameter the checks run each skill with (the smallest instance)."""


class SkillCheckError(ValueError):
    """A generated skill that failed a check; the message is written for the model."""


@dataclass(frozen=True)
class ProbeStates:
    """Real symbolic states of one env, built once per pipeline run and reused per skill."""

    env: str
    z_reset: np.ndarray  # (B, D) z of fresh worlds
    z_prev: np.ndarray  # (M, D) z before a random action
    z_next: np.ndarray  # (M, D) z after it


def probe_states(
    env_name: str, *, num_envs: int = PROBE_ENVS, num_steps: int = PROBE_STEPS, seed: int = 0
) -> ProbeStates:
    """Reset ``num_envs`` real worlds and take ``num_steps`` random actions in each."""
    from scalar.envs.craftax import make_env

    env = make_env(env_name)

    def one_world(key: jax.Array):
        reset_key, walk_key = jax.random.split(key)
        obs, state = env.reset(reset_key)
        z0 = env.observe(obs, state).z

        def step(carry, step_key):
            state, z = carry
            action_key, env_key = jax.random.split(step_key)
            action = jax.random.randint(action_key, (), 0, env.num_actions)
            obs, state, _, _ = env.step(env_key, state, action)
            z_next = env.observe(obs, state).z
            return (state, z_next), (z, z_next)

        _, (z_prev, z_next) = jax.lax.scan(step, (state, z0), jax.random.split(walk_key, num_steps))
        return z0, z_prev, z_next

    keys = jax.random.split(jax.random.PRNGKey(seed), num_envs)
    z0, z_prev, z_next = jax.jit(jax.vmap(one_world))(keys)
    dim = env.registry.size
    return ProbeStates(
        env=env_name,
        z_reset=np.asarray(z0),
        z_prev=np.asarray(z_prev).reshape(-1, dim),
        z_next=np.asarray(z_next).reshape(-1, dim),
    )


# One skill row (K=1), so every spec reuses the same compiled functions.
_done_batch = jax.jit(jax.vmap(skill_done, in_axes=(None, None, 0, None)))
_reward_batch = jax.jit(jax.vmap(skill_reward, in_axes=(None, None, 0, 0, None)))


def _done_at_reset(
    spec: SkillSpec, table: SkillTable, registry: FactorRegistry, probe: ProbeStates
) -> str | None:
    """Why the skill counts as done before it acted, or None when it does not."""
    done = np.asarray(_done_batch(table, 0, jnp.asarray(probe.z_reset), PROBE_N))
    if not done.any():
        return None
    world = int(np.argmax(done))
    holding = [
        f"{c.factor} {c.op} {c.target} (a fresh world has {c.factor} = "
        f"{probe.z_reset[world, registry.index(c.factor)]:g})"
        for c in termination_of(spec)
    ]
    return (
        f"its termination already holds in {int(done.sum())} of {done.size} fresh worlds, "
        f"before the skill has done anything: {'; '.join(holding)}. The termination must "
        f"say that the skill's gain was reached, e.g. its main gain rising to the amount."
    )


def _reward_problem(table: SkillTable, probe: ProbeStates) -> str | None:
    """Why the reward is unusable on the sampled transitions, or None."""
    z_prev, z_next = jnp.asarray(probe.z_prev), jnp.asarray(probe.z_next)
    rewards = np.asarray(_reward_batch(table, 0, z_prev, z_next, PROBE_N))
    if not np.isfinite(rewards).all():
        bad = int((~np.isfinite(rewards)).sum())
        return f"its reward is not finite on {bad} of {rewards.size} sampled steps"
    return None


def check_skill(spec: SkillSpec, registry: FactorRegistry, probe: ProbeStates) -> None:
    """Raise SkillCheckError unless ``spec`` parses, compiles, runs and is consistent."""
    if probe.env != registry.env_name:
        raise ValueError(f"probe states are for {probe.env!r}, registry is {registry.env_name!r}")
    errors = [p for p in skill_problems(spec, registry) if p.severity == "error"]
    if errors:
        raise SkillCheckError("; ".join(f"{p.path}: {p.message}" for p in errors))
    try:
        table = compile_skills([spec], registry, max_skills=1)
    except (ValueError, KeyError) as error:
        raise SkillCheckError(f"it does not compile into a skill table: {error}") from None
    problem = _done_at_reset(spec, table, registry, probe) or _reward_problem(table, probe)
    if problem is not None:
        raise SkillCheckError(problem)
