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

from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import VecEnv
from scalar.rl.chain import ChainEnv, ChainState, PlanArrays
from scalar.rl.config import Derived, PPOConfig, derive
from scalar.rl.learner import PPOHyper, episode_stats, sample_action
from scalar.rl.moe import MoEConfig, apply_moe, init_moe
from scalar.rl.ppo import Batch, compute_gae, ppo_loss
from scalar.rl.update import annealed_lr, make_optimizer, ppo_epochs
from scalar.skills.compile import SkillTable


@dataclass(frozen=True)
class ScalarConfig:
    """Static SCALAR sizes (shapes), fixed for a run."""

    max_skills: int = 32
    """Experts and SkillTable rows (K_max)."""
    max_plan: int = 16
    """Longest plan (prerequisites + target)."""
    shared_layers: int = 1
    """Hidden layers shared by all skills (0-3)."""
    depth: int = 4
    """Hidden layers in total."""
    tile: int = 128
    """Largest routing tile (smaller batches use smaller tiles)."""
    max_active: int | None = None
    """Most distinct skills in one plan (routing padding bound); None = max_plan. The
    curriculum sets it from the goal plan; a plan with more distinct skills is refused."""

    def to_dict(self) -> dict:
        return asdict(self)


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
    obs: jnp.ndarray
    skill: jnp.ndarray
    ppo: Batch


class ScalarLearner:
    """Trains the target of a plan jointly with its prerequisites."""

    def __init__(
        self,
        env: CraftaxEnv,
        ppo: PPOConfig,
        scalar: ScalarConfig,
        frames_per_skill: int,
        vec: VecEnv | None = None,
    ):
        self.ppo, self.scalar = ppo, scalar
        self.derived: Derived = derive(ppo, frames_per_skill)
        vec = vec or VecEnv(env, ppo.num_envs, ppo.reset_ratio)
        self.chain = ChainEnv(vec, scalar.max_plan)
        self.network_config = MoEConfig(
            obs_dim=vec.obs_dim,
            num_actions=vec.num_actions,
            max_skills=scalar.max_skills,
            hidden=ppo.hidden,
            depth=scalar.depth,
            shared_layers=scalar.shared_layers,
            tile=scalar.tile,
            max_active=scalar.max_active or scalar.max_plan,
        )
        self.tx = make_optimizer(ppo.max_grad_norm)
        self.trace_count = 0
        self.update = jax.jit(self._update, donate_argnums=0)
        self._reset_chain = jax.jit(self.chain.reset)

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

    # -- jitted ----------------------------------------------------------------------
    def _rollout(self, state: ScalarState, key):
        plan, table = state.plan, state.table

        def step(chain_state, step_key):
            act_key, env_key = jax.random.split(step_key)
            skill = self.chain.active_skill(chain_state, plan)
            obs = chain_state.vec.obs
            logits, value = self.apply(state.params, obs, skill)
            action, log_prob = sample_action(act_key, logits)
            nxt, info = self.chain.step(
                env_key, chain_state, action, table, plan, state.hyper.reset_prob
            )
            return nxt, (obs, skill, action, log_prob, value, info)

        keys = jax.random.split(key, self.ppo.num_steps)
        return jax.lax.scan(step, state.chain, keys)

    def _update(self, state: ScalarState):
        self.trace_count += 1  # runs only while tracing
        key, roll_key, epoch_key = jax.random.split(state.key, 3)
        chain_state, (obs, skill, actions, log_probs, values, info) = self._rollout(state, roll_key)
        last_skill = self.chain.active_skill(chain_state, state.plan)
        _, last_value = self.apply(state.params, chain_state.vec.obs, last_skill)
        h = state.hyper.ppo
        adv, targets = compute_gae(
            info.reward, values, info.done, last_value, h.gamma, h.gae_lambda
        )
        # PPO trains the plan's experts only: a compact copy of their rows (and of their
        # Adam moments), so the update's cost follows the plan, not the library size.
        active = active_experts(state.plan, self.network_config)
        local = jnp.searchsorted(active, skill).astype(jnp.int32)
        batch = SkillBatch(obs, local, Batch(obs, actions, log_probs, values, adv, targets))
        batch = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
        lr = annealed_lr(h.lr, state.update_step, self.derived.num_updates, self.ppo.anneal_lr)
        compact = replace(self.network_config, max_skills=self.network_config.max_active)

        def loss_fn(p, mb: SkillBatch):
            logits, v = apply_moe(p, mb.obs, mb.skill, compact)
            return ppo_loss(logits, v, mb.ppo, h.clip_eps, h.vf_coef, h.ent_coef)

        params, opt_state, loss = ppo_epochs(
            loss_fn, self.tx, take_experts(state.params, active),
            take_experts(state.opt_state, active), batch, lr, epoch_key,
            self.ppo.update_epochs, self.ppo.num_minibatches,
        )  # fmt: skip
        params = put_experts(state.params, params, active)
        opt_state = put_experts(state.opt_state, opt_state, active)
        metrics = chain_metrics(info, self.scalar.max_plan) | {
            "loss": loss._asdict(),
            "lr": lr,
            "reward_mean": info.reward.mean(),
        }
        new_state = state.replace(
            params=params,
            opt_state=opt_state,
            chain=chain_state,
            key=key,
            update_step=state.update_step + 1,
        )
        return new_state, metrics


EXPERT_KEYS = ("experts", "actor", "critic")
"""Parameter subtrees stacked along a leading expert axis."""


def active_experts(plan: PlanArrays, cfg: MoEConfig) -> jnp.ndarray:
    """(max_active,) sorted distinct expert ids of the plan, padded with max_skills.

    The padding id is out of range: gathers clip it, scatters drop it.
    """
    steps = jnp.arange(plan.skills.shape[0])
    ids = jnp.where(steps < plan.length, plan.skills, cfg.max_skills)
    return jnp.unique(ids, size=cfg.max_active, fill_value=cfg.max_skills).astype(jnp.int32)


def _is_params(node) -> bool:
    return isinstance(node, dict) and "experts" in node


def take_experts(tree, active: jnp.ndarray):
    """``tree`` (params, or an optimizer state holding params-shaped moments) with every
    expert-stacked leaf cut to the rows ``active`` (out-of-range ids clipped)."""

    def take(node):
        if not _is_params(node):
            return node
        return {k: jax.tree.map(lambda x: x[active], v) if k in EXPERT_KEYS else v
                for k, v in node.items()}  # fmt: skip

    return jax.tree.map(take, tree, is_leaf=_is_params)


def put_experts(full, compact, active: jnp.ndarray):
    """``compact`` written back into ``full``: rows ``active`` of the expert-stacked
    leaves (out-of-range ids dropped); everything else is taken from ``compact``."""

    def put(f, c):
        if not _is_params(f):
            return c
        return {
            k: jax.tree.map(lambda a, b: a.at[active].set(b, mode="drop"), f[k], c[k])
            if k in EXPERT_KEYS
            else c[k]
            for k in f
        }

    return jax.tree.map(put, full, compact, is_leaf=_is_params)


def _own(tree):
    """A private copy: the update donates its state, so callers' arrays must not be in it."""
    return jax.tree.map(jnp.array, tree)


def chain_metrics(info, max_plan: int) -> dict[str, jnp.ndarray]:
    """Sums over a (T, N) rollout; the host turns them into rates."""
    return {
        "frames": jnp.float32(info.done.size),
        "target_frames": info.on_target.sum().astype(jnp.float32),
        "target_successes": info.success.sum().astype(jnp.float32),
        "target_attempts": info.reached_end.sum().astype(jnp.float32),
        "step_done": info.step_done.sum((0, 1)).astype(jnp.float32),
        "step_failed": info.step_failed.sum((0, 1)).astype(jnp.float32),
        **episode_stats(info.done, info.episode_return, info.episode_length, info.achievements),
    }
