"""SCALAR-TRXL's learner: the SCALAR learner with a shared Transformer-XL and its memory.

Acting, each env carries its transformer memory (:class:`TXLMemory`). Training cuts
every env's rollout into chunks of ``window_grad`` steps and recomputes each chunk
with gradient, as PPO-TRXL does, then routes the features to the experts of the
skills that acted (the compact update of SCALAR-FC).

Frontier Checkpointing with memory (beyond the paper, whose SCALAR-TRXL runs without
restores): with ``memory_restores`` the frontier snapshot holds the memory beside the
env state, and a restored env gets both back. Its next steps attend to the saved
memory, so training lays out each chunk's keys as [the frontier memory in use at the
chunk's end] + [the M steps before the chunk] + [the chunk]
(:func:`~scalar.rl.transformer_xl.restore_windows`), and every step attends to
exactly the window it acted on. The one case that layout cannot hold, a restored
episode whose frontier was overwritten later in the same chunk, is left out of the
loss (``masked_frac`` says how often: about never). Without ``memory_restores`` a
restored env starts with an empty memory, which the plain layout already covers.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from scalar.algos.ppo_trxl import TRXLConfig, check_trxl
from scalar.algos.scalar.learner import ScalarLearner, ScalarState
from scalar.algos.scalar.moe import MoEConfig
from scalar.algos.scalar.network import BackboneConfig, TRXLSkillNet, trxl_heads
from scalar.rl.ppo import Batch, ppo_loss
from scalar.rl.skeleton import Rollout
from scalar.rl.transformer_xl import chunk_counts, recompute_chunks, restore_windows


@struct.dataclass
class TRXLRunner:
    chain: Any  # ChainState
    memory: Any  # TXLMemory (N, ...)
    restart: jnp.ndarray  # (N,) bool: the memory was just restored from a frontier


@struct.dataclass
class StepRecord:
    """Per-step data a training chunk needs, beside the PPO fields (leaves (T, N, ...))."""

    skill: jnp.ndarray  # skill id that acted
    count: jnp.ndarray  # episode window at acting time
    inputs: jnp.ndarray  # (T, N, L, E) layer inputs while acting
    restart: jnp.ndarray  # first step on a restored memory
    restored: jnp.ndarray  # the episode began at a frontier
    saved: jnp.ndarray  # the frontier was saved at this step


@struct.dataclass
class SkillSteps:
    ppo: Batch  # leaves (T, N, ...)
    skill: jnp.ndarray  # (T, N) what the loss routes by (``routed_ids``)
    record: StepRecord


class ScalarTRXLLearner(ScalarLearner):
    """SCALAR with a Transformer-XL backbone; minibatches are whole per-env sequences."""

    sequences = True

    def __init__(
        self, env, ppo: TRXLConfig, scalar, frames_per_skill: int, vec=None, memory_restores=True
    ):
        if not isinstance(ppo, TRXLConfig):
            raise ValueError("SCALAR-TRXL takes a TRXLConfig (the transformer's sizes)")
        check_trxl(ppo)
        if scalar.shared_layers != 0:
            raise ValueError("SCALAR-TRXL shares the whole transformer: shared_layers must be 0")
        self.memory_restores = bool(memory_restores)
        super().__init__(env, ppo, scalar, frames_per_skill, vec)

    def make_net(self, vec, moe: MoEConfig):
        backbone = BackboneConfig("trxl", vec.obs_dim, self.ppo.backbone(vec).to_dict())
        return TRXLSkillNet(trxl_heads(moe, self.ppo.embed), backbone)

    # -- the rollout --------------------------------------------------------------------
    def runner_of(self, state: ScalarState) -> TRXLRunner:
        return TRXLRunner(state.chain, state.memory, jnp.zeros((self.ppo.num_envs,), bool))

    def with_runner(self, state: ScalarState, runner: TRXLRunner):
        return state.replace(chain=runner.chain, memory=runner.memory)

    def collect(self, state: ScalarState, key):
        """The rollout in chunks; after each chunk the frontier memories are noted.

        Memories (the live ones and the frontiers') are first re-projected under the
        current parameters, so what acting sees is what training recomputes.
        """
        params, net = state.params, self.net
        chain = state.chain
        if self.memory_restores:
            agent = net.refresh(params, chain.frontier.agent)
            chain = chain.replace(frontier=chain.frontier.replace(agent=agent))
        state = state.replace(chain=chain, memory=net.refresh(params, state.memory))
        start = state.memory.cache
        g, t = self.ppo.window_grad, self.ppo.num_steps

        def one(runner, step_key):
            runner, data, info = self.step(state, runner, step_key)
            return runner, (data, info)

        def chunk(runner, keys):
            runner, out = jax.lax.scan(one, runner, keys)
            agent = runner.chain.frontier.agent
            return runner, (out, agent.cache if self.memory_restores else ())

        keys = jax.random.split(key, t)
        keys = keys.reshape((t // g, g) + keys.shape[1:])
        runner, ((rollout, info), frontiers) = jax.lax.scan(chunk, self.runner_of(state), keys)
        merge = lambda x: x.reshape((t,) + x.shape[2:])  # noqa: E731 (C, G, ...) -> (T, ...)
        rollout, info = jax.tree.map(merge, (rollout, info))
        return runner, rollout.replace(extras=(rollout.extras, start, frontiers)), info

    def step(self, state: ScalarState, runner: TRXLRunner, key):
        tr = self.transition(state, runner.chain, runner.memory, key)
        info = tr.info
        record = StepRecord(
            tr.skill,
            runner.memory.count,
            tr.step.inputs[:, 0],
            runner.restart,
            runner.chain.restored,
            info.saved,
        )
        data = Rollout(tr.obs, tr.action, tr.log_prob, tr.value, info.reward, info.done, record)
        return TRXLRunner(tr.chain, tr.memory, info.restored_now), data, info

    def bootstrap(self, state: ScalarState, runner: TRXLRunner):
        skill = self.chain.active_skill(runner.chain, state.plan)
        return self.net.act(state.params, runner.memory, runner.chain.vec.obs, skill)[1]

    # -- the update ---------------------------------------------------------------------
    def acted(self, rollout: Rollout) -> jnp.ndarray:
        return rollout.extras[0].skill

    def batch(self, state: ScalarState, rollout: Rollout, adv, targets):
        record, start, frontiers = rollout.extras
        local = self.routed_ids(state, record.skill)
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        if self.memory_restores:
            frontiers = jnp.swapaxes(frontiers, 0, 1)  # (N, C, M, L, E): split by env
        return SkillSteps(ppo, local, record), (start, frontiers)

    def expert_params(self, params):
        return params["heads"]

    def forward(self, state: ScalarState, params, steps: SkillSteps, starts):
        """Recompute a minibatch of sequences: (logits (T, B, A), values (T, B), kept (T, B))."""
        start, frontiers = starts
        g, m = self.ppo.window_grad, self.ppo.memory_len
        rec = steps.record
        to_bt = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731  (T, B, ...) <-> (B, T, ...)
        b, t = steps.skill.shape[1], steps.skill.shape[0]
        backbone = params["backbone"]
        net = self.net
        if self.memory_restores:
            visible, distances = restore_windows(to_bt(rec.count), to_bt(rec.restart), g, m)
            saved = jnp.swapaxes(frontiers, 0, 1)  # (C, B, M, L, E)

            def chunk(o, cache, front, vis, dist):
                keys, values = net.memory_kv(backbone, jnp.concatenate([front, cache], axis=1))
                return net.features(backbone, o, keys, values, None, (vis, dist))[0]

            per_chunk = (saved, visible, distances)
            kept = ~_lost(to_bt(rec.restart), to_bt(rec.restored), to_bt(rec.saved), g)
        else:

            def chunk(o, cache, n):
                keys, values = net.memory_kv(backbone, cache)
                return net.features(backbone, o, keys, values, n)[0]

            per_chunk = (chunk_counts(to_bt(rec.count), g),)  # (C, B, G)
            kept = jnp.ones((b, t), bool)
        x = recompute_chunks(chunk, start, to_bt(rec.inputs), to_bt(steps.ppo.obs), g, *per_chunk)
        x = x.reshape(b * t, -1)  # (B*T, E), env-major
        skill = to_bt(steps.skill).reshape(-1)
        logits, values = self.route_experts(state, params, x, skill)
        back = lambda y: to_bt(y.reshape((b, t) + y.shape[1:]))  # noqa: E731 -> (T, B, ...)
        return back(logits), back(values), to_bt(kept)

    def loss(self, state: ScalarState, params, minibatch):
        steps, starts = minibatch
        h = state.hyper.ppo
        logits, values, kept = self.forward(state, params, steps, starts)
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        ppo = jax.tree.map(flat, steps.ppo)
        loss, info = ppo_loss(
            flat(logits), flat(values), ppo, h.clip_eps, h.vf_coef, h.ent_coef, flat(kept)
        )
        return loss, info

    def metrics(self, state: ScalarState, rollout: Rollout, info) -> dict:
        record = rollout.extras[0]
        out = super().metrics(state, rollout, info)
        if self.memory_restores:
            lost = _lost(record.restart.T, record.restored.T, record.saved.T, self.ppo.window_grad)
            out["masked_frac"] = lost.mean()
            out["memory_restores"] = info.restored_now.sum().astype(jnp.float32)
        return out


def _lost(restart, restored, saved, chunk: int) -> jnp.ndarray:
    """(B, T) steps whose acting window the chunk layout cannot hold: in an episode
    restored within this rollout, with the frontier saved anew later in the chunk (the
    chunk's frontier memory is then not the one the episode began from)."""
    b, t = saved.shape
    restarted = jax.lax.cummax(restart.astype(jnp.int32), axis=1) > 0
    s = saved.reshape(b, t // chunk, chunk).astype(jnp.int32)
    later = (jnp.cumsum(s[..., ::-1], axis=-1)[..., ::-1] - s) > 0
    return restored & restarted & later.reshape(b, t)
