"""One episode of a trained policy, rendered with Craftax's own renderer, for the GIF of
``scalar report``: SCALAR runs its goal plan with the active skill written on each
frame; a baseline its policy with the step and action. Rolled on the host one jitted
step at a time (one compile), capped at ``EPISODE_CAP`` steps."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from scalar.experiments.report_io import Skip, goal_plan, plan_text, run_config

EPISODE_CAP = 300
"""Steps of the rendered episode at most (one frame each)."""


BLOCK_PIXELS = 16
"""Craftax's smallest human-readable texture size; the page scales the GIF up."""


class Carry(NamedTuple):
    env_state: Any
    obs: Any  # (obs_dim,)
    z: Any  # (D,)
    pointer: Any  # () int32 active plan step (SCALAR)
    memory: Any  # the policy's carry, batch of 1


def _fresh(env, key):
    """A fresh world with strongly typed leaves, so the step compiles once."""
    import jax
    import jax.numpy as jnp

    base, state = env.reset(key)
    state = jax.tree.map(lambda x: jax.lax.convert_element_type(x, jnp.asarray(x).dtype), state)
    return env.observe(base, state), state


def scalar_episode(run: Path) -> tuple[list, str]:
    import jax
    import jax.numpy as jnp

    from scalar.algos.scalar.chain import PlanArrays, first_open_step
    from scalar.algos.scalar.library import load_library
    from scalar.algos.scalar.network import make_skill_net
    from scalar.envs.craftax import CraftaxEnv
    from scalar.planner.render import step_label
    from scalar.rl.checkpoint import CheckpointError
    from scalar.skills import parse_kb
    from scalar.skills.compile import compile_skills, skill_done, skill_index

    cfg = run_config(run)
    try:
        library = load_library(run / "library")
    except CheckpointError as err:
        raise Skip(f"library: {err}") from None
    env, net = CraftaxEnv(cfg.env), make_skill_net(library.moe, library.backbone)
    kb = parse_kb(library.kb)
    steps = goal_plan(kb, cfg)
    ids = skill_index(kb.skills)
    table_ = compile_skills(kb.skills, env.registry, max_skills=library.moe.max_skills)
    plan = PlanArrays.build([(ids[s.skill], s.n) for s in steps], cfg.scalar.max_plan)

    def start(key):
        seen, state = _fresh(env, key)
        pointer = first_open_step(table_, plan, seen.z, jnp.int32(0))
        return Carry(state, seen.obs, seen.z, pointer, net.empty_memory(1))

    def step(params, carry, key):
        act_key, env_key = jax.random.split(key)
        index = jnp.minimum(carry.pointer, plan.length - 1)
        skill = plan.skills[index]
        logits, _, out = net.act(params, carry.memory, carry.obs[None], skill[None])
        action = jax.random.categorical(act_key, logits[0])
        base, state, _, done = env.step(env_key, carry.env_state, action)
        seen = env.observe(base, state)
        finished = skill_done(table_, skill, seen.z, plan.targets[index])
        pointer = jnp.where(
            finished, first_open_step(table_, plan, seen.z, index + 1), carry.pointer
        )
        memory = net.advance(carry.memory, out, done[None])
        return (
            Carry(state, seen.obs, seen.z, pointer, memory),
            action,
            done | (pointer >= plan.length),
        )

    def label(carry) -> str:
        pointer = int(carry.pointer)
        return step_label(steps[pointer]) if pointer < len(steps) else "goal reached"

    frames = roll(env, jax.jit(start), jax.jit(step), library.params, label)
    return (
        frames,
        f"Goal {cfg.goal}: {plan_text(steps)}; the active skill on each frame.",
    )


def baseline_episode(run: Path) -> tuple[list, str]:
    import jax

    from scalar.envs.craftax import CraftaxEnv
    from scalar.experiments.rundir import RunDir, RunDirError
    from scalar.rl.checkpoint import CheckpointError, load_policy

    try:
        policy, env_cfg, meta = load_policy(RunDir.open(run).require_finished())
    except (RunDirError, CheckpointError) as err:
        raise Skip(f"policy: {err}") from None
    env = CraftaxEnv(env_cfg)

    def start(key):
        seen, state = _fresh(env, key)
        return Carry(state, seen.obs, seen.z, 0, policy.init(1))

    def step(params, carry, key):
        act_key, env_key = jax.random.split(key)
        actions, memory = policy.act(act_key, carry.obs[None], carry.memory)
        base, state, _, done = env.step(env_key, carry.env_state, actions[0])
        seen = env.observe(base, state)
        return Carry(state, seen.obs, seen.z, carry.pointer, memory), actions[0], done

    name = str(meta.get("algo", "?"))
    frames = roll(env, jax.jit(start), jax.jit(step), (), lambda carry: name)
    return frames, f"{name} policy; the step number and action on each frame."


def roll(env, start, step, params, label: Callable[[Carry], str], seed: int = 0) -> list:
    """One episode on the host, a jitted step at a time, each state rendered and
    captioned (step, action, ``label``); at most EPISODE_CAP steps."""
    import jax

    render, actions = renderer(env)
    key, reset_key = jax.random.split(jax.random.PRNGKey(seed))
    carry, frames = start(reset_key), []
    for t in range(EPISODE_CAP):
        key, step_key = jax.random.split(key)
        following, action, done = step(params, carry, step_key)
        frames.append(
            caption(render(carry.env_state), f"t={t} {actions[int(action)]}", label(carry))
        )
        carry = following
        if bool(done):
            break
    frames.append(caption(render(carry.env_state), f"t={len(frames)} episode over", label(carry)))
    return frames


def renderer(env) -> tuple[Callable, list[str]]:
    """Craftax's pixel renderer for the env (jitted) and its action names."""
    import contextlib

    import jax

    if env.classic:
        from craftax.craftax_classic.constants import Action
        from craftax.craftax_classic.renderer import make_craftax_pixel_renderer
    else:
        from craftax.craftax.constants import Action
        from craftax.craftax.renderer import make_craftax_pixel_renderer
    with contextlib.redirect_stdout(io.StringIO()):  # it prints where textures come from
        render = make_craftax_pixel_renderer(BLOCK_PIXELS)
    return jax.jit(render), [a.name for a in sorted(Action, key=lambda a: a.value)]


def caption(pixels, top: str, bottom: str):
    """The frame (H, W, 3) uint8 under a two-line banner."""
    import numpy as np
    from PIL import Image, ImageDraw

    frame = np.clip(np.asarray(pixels), 0, 255).astype(np.uint8)
    image = Image.new("RGB", (frame.shape[1], frame.shape[0] + 24), (20, 20, 20))
    image.paste(Image.fromarray(frame), (0, 24))
    draw = ImageDraw.Draw(image)
    draw.text((2, 1), top, fill=(230, 230, 230))
    draw.text((2, 12), bottom, fill=(255, 217, 102))
    return np.asarray(image)
