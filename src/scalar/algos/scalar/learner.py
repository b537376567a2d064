"""SCALAR learner: skill-chain rollouts, SCALAR-FC experts, one joint PPO update.

GAE runs over the whole trajectory: a step's value comes from the critic of the
skill that was active, so the advantage of the last step of one skill bootstraps
from the next skill's critic. A step is discounted by the run's gamma, or by its
skill's ``reward.discount`` where that is higher. One PPO update trains every skill
that acted on its own samples (each routed to its expert), with the shared trunk
trained by all.

The skill table and the plan are part of the traced state: the host swaps them
between skills (``set_task``) and nothing recompiles.

This module is SCALAR-FC's learner; SCALAR-TRXL's (:mod:`scalar.algos.scalar.trxl`)
is the same learner with a memory and sequence minibatches. Both act through a
:class:`~scalar.algos.scalar.network.SkillNet` (``transition``), which is also what
recording and evaluation call.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.scalar.chain import ChainEnv, ChainState, PlanArrays
from scalar.algos.scalar.moe import (
    MoEConfig,
    active_experts,
    apply_moe,
    put_experts,
    take_experts,
)
from scalar.algos.scalar.network import FCSkillNet
from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import VecEnv, replace_rows
from scalar.rl.config import PPOConfig
from scalar.rl.encoder import layout_name_for
from scalar.rl.ppo import Batch, compute_gae, ppo_loss
from scalar.rl.skeleton import (
    EpisodeStats,
    PPOHyper,
    PPOSkeleton,
    Rollout,
    episode_stats,
    flatten_steps,
    sample_action,
)
from scalar.skills.compile import SkillTable, step_discount

TRAIN_EXPERTS = ("plan", "target")
"""``ScalarConfig.train_experts``'s values."""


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
    backbone: str = "fc"
    """``fc`` (SCALAR-FC) or ``trxl`` (SCALAR-TRXL: a shared Transformer-XL before the
    experts, whose sizes are the PPO config's, a TRXLConfig)."""
    memory_restores: bool = True
    """SCALAR-TRXL with restores: a frontier snapshot holds the agent's memory beside the
    env state and both are restored. False restores the env with an empty memory (the
    ablation). Ignored by SCALAR-FC and when the restore probability is 0."""
    train_experts: str = "plan"
    """Which experts an update trains. ``plan``: every skill that acted, each on its own
    samples (the authors' code, and §3: an earlier skill's advantage includes the later
    skills' rewards, so it learns to end in states that help them). ``target``: the
    target's expert alone, the prerequisites' experts fixed while their samples still
    train the shared layers (Appendix D: "only current skill head parameters update");
    its update costs the same whatever the plan's size."""

    def __post_init__(self) -> None:
        if self.train_experts not in TRAIN_EXPERTS:
            raise ValueError(
                f"train_experts must be one of {', '.join(TRAIN_EXPERTS)}, "
                f"got {self.train_experts!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def moe_config(
    scalar: ScalarConfig, obs_dim: int, num_actions: int, hidden: int, layout: str | None = None
) -> MoEConfig:
    """The SCALAR-FC network a ScalarConfig describes (the one place MoEConfig is built);
    ``layout``: the observation's, for the structured first layer (None: dense)."""
    return MoEConfig(
        obs_dim=obs_dim,
        num_actions=num_actions,
        max_skills=scalar.max_skills,
        hidden=hidden,
        depth=scalar.depth,
        shared_layers=scalar.shared_layers,
        tile=scalar.tile,
        max_active=min(scalar.max_active or scalar.max_plan, scalar.max_skills),
        layout=layout,
    )


@struct.dataclass
class ScalarHyper:
    ppo: PPOHyper
    reset_prob: jnp.ndarray  # () Frontier Checkpointing restore probability
    horizon: jnp.ndarray  # () float32: the current skill's budget in updates (lr anneal)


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
    memory: Any = ()  # the agent's per-env memory (SCALAR-TRXL), () for SCALAR-FC


class Transition(NamedTuple):
    """One acting step of every env on the chain (``ScalarLearner.transition``)."""

    obs: jnp.ndarray  # (N, obs_dim) what the action was taken on
    skill: jnp.ndarray  # (N,) skill id that acted
    action: jnp.ndarray
    log_prob: jnp.ndarray
    value: jnp.ndarray
    step: Any  # what the network added to the memory (its StepOutput), or ()
    info: Any  # ChainInfo
    z_next: jnp.ndarray  # (N, D) after the step, before any reset
    chain: ChainState  # after the step
    memory: Any  # after the step: reset where an episode ended, restored with the frontier


@struct.dataclass
class SkillBatch:
    obs: jnp.ndarray  # (B, obs_dim)
    skill: jnp.ndarray  # (B,) what the loss routes by (``ScalarLearner.routed_ids``)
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
        layout = layout_name_for(vec) if ppo.encoder == "structured" else None
        moe = moe_config(scalar, vec.obs_dim, vec.num_actions, ppo.hidden, layout)
        self.net = self.make_net(vec, moe)
        self.network_config = self.net.moe
        """The routed experts' layout (for SCALAR-TRXL, over the transformer's features)."""
        self.compact = replace(self.network_config, max_skills=self.network_config.max_active)
        """The plan's experts only: what each PPO update trains."""
        self._reset_chain = jax.jit(self.chain.reset)
        super().__init__(ppo, frames_per_skill)

    memory_restores = False
    """Whether frontier snapshots hold the agent's memory (SCALAR-TRXL)."""

    def make_net(self, vec, moe: MoEConfig):
        """The acting network, given the experts' layout over the observation."""
        if self.scalar.backbone != "fc":
            raise ValueError(f"backbone {self.scalar.backbone!r} needs its own learner")
        return FCSkillNet(moe)

    def frontier_template(self):
        """The agent memory a fresh frontier holds (saved beside env states), or ()."""
        return self.net.empty_memory(self.ppo.num_envs) if self.memory_restores else ()

    def init(self, key, table: SkillTable, plan: PlanArrays, reset_prob: float) -> ScalarState:
        self.check_plan(plan)
        table, plan = _own(table), _own(plan)
        net_key, env_key, key = jax.random.split(key, 3)
        params = self.net.init(net_key)
        return ScalarState(
            params=params,
            opt_state=self.tx.init(params),
            chain=self._reset_chain(env_key, table, plan, self.frontier_template()),
            hyper=ScalarHyper(
                PPOHyper.from_config(self.ppo),
                jnp.float32(reset_prob),
                jnp.float32(self.derived.num_updates),
            ),
            table=table,
            plan=plan,
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            memory=self.net.empty_memory(self.ppo.num_envs),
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

    def set_task(
        self, state: ScalarState, table: SkillTable, plan: PlanArrays, updates: int | None = None
    ) -> ScalarState:
        """Switch to a new plan (and table): fresh worlds, lr schedule restarts and anneals
        over ``updates`` (default: ``frames_per_skill``'s), which is data: no recompile."""
        self.check_plan(plan)
        table, plan = _own(table), _own(plan)
        key, env_key = jax.random.split(state.key)
        horizon = jnp.float32(updates if updates is not None else self.derived.num_updates)
        return state.replace(
            hyper=state.hyper.replace(horizon=horizon),
            chain=self._reset_chain(env_key, table, plan, self.frontier_template()),
            table=table,
            plan=plan,
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            memory=self.net.empty_memory(self.ppo.num_envs),
        )

    def transition(self, state: ScalarState, chain: ChainState, memory, key) -> Transition:
        """Every env acts with its active skill's expert (and its memory) and steps.

        The memory after the step is saved beside the env state where the frontier is
        reached (``memory_restores``), emptied where an episode ended, and replaced by
        the frontier's where the env restores it.
        """
        act_key, env_key = jax.random.split(key)
        skill = self.chain.active_skill(chain, state.plan)
        obs = chain.vec.obs
        logits, value, step = self.net.act(state.params, memory, obs, skill)
        action, log_prob = sample_action(act_key, logits)
        carried = self.net.advance(memory, step, jnp.zeros(obs.shape[:1], bool))
        nxt, info, z_next = self.chain.step_observed(
            env_key,
            chain,
            action,
            state.table,
            state.plan,
            state.hyper.reset_prob,
            carried if self.memory_restores else (),
        )
        if self.net.has_memory:
            carried = carried.replace(count=jnp.where(info.done, 0, carried.count))
            if self.memory_restores:
                restored, saved = info.restored_now, nxt.frontier.agent
                carried = replace_rows(restored, carried, saved, self.chain.vec.num_resets)
        return Transition(obs, skill, action, log_prob, value, step, info, z_next, nxt, carried)

    # -- skeleton hooks (jitted) ------------------------------------------------------
    def runner_of(self, state: ScalarState):
        return state.chain

    def with_runner(self, state: ScalarState, chain: ChainState):
        return state.replace(chain=chain)

    def ppo_hyper(self, state: ScalarState) -> PPOHyper:
        return state.hyper.ppo

    def anneal_horizon(self, state: ScalarState):
        return state.hyper.horizon

    def step(self, state: ScalarState, chain_state: ChainState, key):
        t = self.transition(state, chain_state, (), key)
        info = t.info
        rollout = Rollout(t.obs, t.action, t.log_prob, t.value, info.reward, info.done, t.skill)
        return t.chain, rollout, info

    def bootstrap(self, state: ScalarState, chain_state: ChainState):
        skill = self.chain.active_skill(chain_state, state.plan)
        return self.net.act(state.params, (), chain_state.vec.obs, skill)[1]

    def acted(self, rollout: Rollout) -> jnp.ndarray:
        """(T, N) skill ids that acted at each step of ``rollout``."""
        return rollout.extras

    def advantages(self, state: ScalarState, rollout: Rollout, last_value):
        # each step is discounted by the run's gamma, or by the reward.discount of the
        # skill that acted where that is higher; advantages still cross skill boundaries
        h = state.hyper.ppo
        gamma = step_discount(state.table, self.acted(rollout), h.gamma)
        adv, targets = compute_gae(
            rollout.rewards, rollout.values, rollout.dones, last_value, gamma, h.gae_lambda
        )
        return state, rollout, adv, targets

    def batch(self, state: ScalarState, rollout: Rollout, adv, targets):
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        return flatten_steps(SkillBatch(rollout.obs, self.routed_ids(state, rollout.extras), ppo))

    @property
    def owns_one(self) -> bool:
        """Whether an update trains the target's expert alone (``train_experts``)."""
        return self.scalar.train_experts == "target"

    def trained_experts(self, state: ScalarState) -> jnp.ndarray:
        """Expert ids an update trains: the plan's distinct skills (padded), or the target."""
        if self.owns_one:
            return target_expert(state.plan)[None]
        return active_experts(state.plan, self.network_config)

    def routed_ids(self, state: ScalarState, skill: jnp.ndarray) -> jnp.ndarray:
        """What the loss routes samples by: their expert's rank within the compact copy of
        the plan's experts, or (one trained expert) their skill id in the library."""
        if self.owns_one:
            return skill.astype(jnp.int32)
        active = active_experts(state.plan, self.network_config)
        return jnp.searchsorted(active, skill).astype(jnp.int32)

    def trainable(self, state: ScalarState):
        # PPO trains the plan's experts only (or the target's): a compact copy of their
        # rows (and of their Adam moments), so the update's cost follows the plan, not
        # the library size.
        trained = self.trained_experts(state)
        return take_experts(state.params, trained), take_experts(state.opt_state, trained)

    def after_epochs(self, state: ScalarState, params, opt_state, batch, key):
        trained = self.trained_experts(state)
        return state.replace(
            params=put_experts(state.params, params, trained),
            opt_state=put_experts(state.opt_state, opt_state, trained),
        )

    def expert_params(self, params):
        """The routed experts' parameters within the network's (SCALAR-FC: all of them)."""
        return params

    def route_experts(self, state: ScalarState, params, x, skill):
        """(logits, values) of the trained copy ``params``' experts on features ``x``,
        samples routed by ``routed_ids``; with one trained expert, the plan's other
        experts are the state's, fixed."""
        heads = self.expert_params(params)
        if self.owns_one:
            fixed = self.expert_params(state.params)
            own = target_expert(state.plan)
            return apply_moe(heads, x, skill, self.network_config, fixed=fixed, own=own)
        return apply_moe(heads, x, skill, self.compact)

    def loss(self, state: ScalarState, params, mb: SkillBatch):
        h = state.hyper.ppo
        logits, values = self.route_experts(state, params, mb.obs, mb.skill)
        return ppo_loss(logits, values, mb.ppo, h.clip_eps, h.vf_coef, h.ent_coef)

    def metrics(self, state: ScalarState, rollout: Rollout, info) -> dict:
        return chain_metrics(info, self.scalar.max_plan) | {"reward_mean": rollout.rewards.mean()}


def target_expert(plan: PlanArrays) -> jnp.ndarray:
    """() int32: the plan's target skill (its last step)."""
    return plan.skills[jnp.maximum(plan.length - 1, 0)].astype(jnp.int32)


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
