"""SCALAR learner: skill-chain rollouts, SCALAR-FC experts, one joint PPO update.

GAE runs over the whole trajectory: a step's value comes from the critic of the
skill that was active, so the advantage of the last step of one skill bootstraps
from the next skill's critic. One PPO update trains every skill that acted on its
own samples (each routed to its expert), with the shared trunk trained by all.

The skill table and the plan are part of the traced state: the host swaps them
between skills (``set_task``) and nothing recompiles.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.scalar.chain import ChainEnv, ChainState, PlanArrays
from scalar.algos.scalar.moe import (
    MoEConfig,
    active_experts,
    apply_moe,
    init_moe,
    put_experts,
    take_experts,
)
from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import VecEnv
from scalar.rl.config import PPOConfig
from scalar.rl.ppo import Batch, ppo_loss
from scalar.rl.skeleton import (
    EpisodeStats,
    PPOHyper,
    PPOSkeleton,
    Rollout,
    episode_stats,
    flatten_steps,
    sample_action,
)
from scalar.skills.compile import SkillTable


@dataclass(frozen=True)
class ScalarConfig:
    """Static SCALAR sizes (shapes), fixed for a run. The MoE network's sizes are derived
    from these (``moe_config``), never set separately."""

    max_skills: int = 32
    """K_max: experts allocated and SkillTable rows."""
    max_plan: int = 16
    """Longest plan (prerequisites + target)."""
    shared_layers: int = 1
    """Hidden layers shared by all skills (0-3)."""
    depth: int = 4
    """Hidden layers in total."""
    tile: int = 128
    """Largest routing tile (smaller batches use smaller tiles)."""
    max_active: int | None = None
    """Most distinct skills in one plan, which bounds the routing padding; None: max_plan.
    The curriculum sets it from the goal plan; a plan with more distinct skills is
    refused (``check_plan``)."""

    def to_dict(self) -> dict:
        return asdict(self)


def moe_config(scalar: ScalarConfig, obs_dim: int, num_actions: int, hidden: int) -> MoEConfig:
    """The SCALAR-FC network a ScalarConfig describes (the one place MoEConfig is built)."""
    return MoEConfig(
        obs_dim=obs_dim,
        num_actions=num_actions,
        max_skills=scalar.max_skills,
        hidden=hidden,
        depth=scalar.depth,
        shared_layers=scalar.shared_layers,
        tile=scalar.tile,
        max_active=min(scalar.max_active or scalar.max_plan, scalar.max_skills),
    )


@struct.dataclass
class ScalarHyper:
    ppo: PPOHyper
    reset_prob: jnp.ndarray  # () Frontier Checkpointing restore probability


@struct.dataclass
class ScalarState:
    params: Any
    opt_state: Any
    chain: ChainState
    hyper: ScalarHyper
    table: SkillTable
    plan: PlanArrays
    key: jax.Array
    update_step: jnp.ndarray  # () int32, counted from the start of the current skill


@struct.dataclass
class SkillBatch:
    obs: jnp.ndarray  # (B, obs_dim)
    skill: jnp.ndarray  # (B,) expert index within the compact copy of the plan's experts
    ppo: Batch


class ScalarLearner(PPOSkeleton):
    """Trains the target of a plan jointly with its prerequisites (the PPO skeleton with
    skill-chain rollouts, routed experts and a compact update of the plan's experts)."""

    def __init__(
        self,
        env: CraftaxEnv,
        ppo: PPOConfig,
        scalar: ScalarConfig,
        frames_per_skill: int,
        vec: VecEnv | None = None,
    ):
        self.ppo, self.scalar = ppo, scalar
        vec = vec or VecEnv(env, ppo.num_envs)
        self.chain = ChainEnv(vec, scalar.max_plan)
        self.network_config = moe_config(scalar, vec.obs_dim, vec.num_actions, ppo.hidden)
        self.compact = replace(self.network_config, max_skills=self.network_config.max_active)
        """The plan's experts only: what each PPO update trains."""
        self._reset_chain = jax.jit(self.chain.reset)
        super().__init__(ppo, frames_per_skill)

    def apply(self, params, obs, skill):
        return apply_moe(params, obs, skill, self.network_config)

    def init(self, key, table: SkillTable, plan: PlanArrays, reset_prob: float) -> ScalarState:
        self.check_plan(plan)
        table, plan = _own(table), _own(plan)
        net_key, env_key, key = jax.random.split(key, 3)
        params = init_moe(net_key, self.network_config)
        return ScalarState(
            params=params,
            opt_state=self.tx.init(params),
            chain=self._reset_chain(env_key, table, plan),
            hyper=ScalarHyper(PPOHyper.from_config(self.ppo), jnp.float32(reset_prob)),
            table=table,
            plan=plan,
            key=key,
            update_step=jnp.zeros((), jnp.int32),
        )

    def check_plan(self, plan: PlanArrays) -> None:
        """Refuse a plan whose distinct skills exceed the routing bound (wrong routing)."""
        length = int(plan.length)
        distinct = len(set(jax.device_get(plan.skills)[:length].tolist()))
        if distinct > self.network_config.max_active:
            raise ValueError(
                f"plan has {distinct} distinct skills; this learner routes at most "
                f"{self.network_config.max_active} (ScalarConfig.max_active)"
            )

    def set_task(self, state: ScalarState, table: SkillTable, plan: PlanArrays) -> ScalarState:
        """Switch to a new plan (and table): fresh worlds, lr schedule restarts."""
        self.check_plan(plan)
        table, plan = _own(table), _own(plan)
        key, env_key = jax.random.split(state.key)
        return state.replace(
            chain=self._reset_chain(env_key, table, plan),
            table=table,
            plan=plan,
            key=key,
            update_step=jnp.zeros((), jnp.int32),
        )

    # -- skeleton hooks (jitted) ------------------------------------------------------
    def runner_of(self, state: ScalarState):
        return state.chain

    def with_runner(self, state: ScalarState, chain: ChainState):
        return state.replace(chain=chain)

    def ppo_hyper(self, state: ScalarState) -> PPOHyper:
        return state.hyper.ppo

    def step(self, state: ScalarState, chain_state: ChainState, key):
        act_key, env_key = jax.random.split(key)
        skill = self.chain.active_skill(chain_state, state.plan)
        obs = chain_state.vec.obs
        logits, value = self.apply(state.params, obs, skill)
        action, log_prob = sample_action(act_key, logits)
        nxt, info = self.chain.step(
            env_key, chain_state, action, state.table, state.plan, state.hyper.reset_prob
        )
        return nxt, Rollout(obs, action, log_prob, value, info.reward, info.done, skill), info

    def bootstrap(self, state: ScalarState, chain_state: ChainState):
        skill = self.chain.active_skill(chain_state, state.plan)
        return self.apply(state.params, chain_state.vec.obs, skill)[1]

    def batch(self, state: ScalarState, rollout: Rollout, adv, targets):
        # samples are routed within the compact copy: their expert's rank in the plan
        active = active_experts(state.plan, self.network_config)
        local = jnp.searchsorted(active, rollout.extras).astype(jnp.int32)
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        return flatten_steps(SkillBatch(rollout.obs, local, ppo))

    def trainable(self, state: ScalarState):
        # PPO trains the plan's experts only: a compact copy of their rows (and of their
        # Adam moments), so the update's cost follows the plan, not the library size.
        active = active_experts(state.plan, self.network_config)
        return take_experts(state.params, active), take_experts(state.opt_state, active)

    def after_epochs(self, state: ScalarState, params, opt_state, batch, key):
        active = active_experts(state.plan, self.network_config)
        return state.replace(
            params=put_experts(state.params, params, active),
            opt_state=put_experts(state.opt_state, opt_state, active),
        )

    def loss(self, state: ScalarState, params, mb: SkillBatch):
        h = state.hyper.ppo
        logits, values = apply_moe(params, mb.obs, mb.skill, self.compact)
        return ppo_loss(logits, values, mb.ppo, h.clip_eps, h.vf_coef, h.ent_coef)

    def metrics(self, state: ScalarState, rollout: Rollout, info) -> dict:
        return chain_metrics(info, self.scalar.max_plan) | {"reward_mean": rollout.rewards.mean()}


def _own(tree):
    """A private copy: the update donates its state, so callers' arrays must not be in it."""
    return jax.tree.map(jnp.array, tree)


def chain_metrics(info, max_plan: int) -> dict[str, jnp.ndarray]:
    """Sums over a (T, N) rollout; the host turns them into rates."""
    episodes = EpisodeStats(info.done, info.episode_return, info.episode_length, info.achievements)
    return {
        "frames": jnp.float32(info.done.size),
        "target_frames": info.on_target.sum().astype(jnp.float32),
        "target_successes": info.success.sum().astype(jnp.float32),
        "target_attempts": info.reached_end.sum().astype(jnp.float32),
        "step_done": info.step_done.sum((0, 1)).astype(jnp.float32),
        "step_failed": info.step_failed.sum((0, 1)).astype(jnp.float32),
        **episode_stats(episodes),
    }
