"""PPO-RND (paper Appendix D): PPO-FC plus random network distillation (Burda et al.).

A fixed, randomly initialised target network and a trained predictor (three 256-unit
ReLU layers each, 32-dimensional outputs) read the normalised next observation; the
predictor's squared error is the intrinsic reward, high where the predictor has not
been trained. Observations are normalised by running moments before both networks
see them. Intrinsic rewards are divided by a running estimate of the spread of their
discounted returns, and have their own, non-episodic value stream (the critic's
second output). Advantages combine as ``ext_coef * A_ext + int_coef * A_int``; the
predictor trains on a quarter of each minibatch (``predictor_proportion``), on
its own learning rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from scalar.algos.ppo_fc import PPOFCLearner, actor_critic_policy
from scalar.rl.algorithm import Algorithm
from scalar.rl.config import PPO_CPU, PPO_PAPER, PPO_SMOKE, PPOConfig
from scalar.rl.networks import MLP, ActorCriticConfig
from scalar.rl.ppo import Batch, LossInfo, compute_gae, ppo_loss
from scalar.rl.skeleton import Rollout, flatten_steps


@dataclass(frozen=True)
class RNDConfig(PPOConfig):
    """PPO-FC's values plus the RND bonus (paper Table 3's RND line)."""

    rnd_lr: float = 3e-4
    """Predictor learning rate (constant)."""
    rnd_hidden: int = 256
    """Width of the target's and the predictor's three ReLU layers."""
    rnd_embedding: int = 32
    """Output size of the target and the predictor."""
    int_reward_coef: float = 1.0
    """Scale of the (normalised) intrinsic reward."""
    ext_coef: float = 2.0
    """Weight of the extrinsic advantages."""
    int_coef: float = 1.0
    """Weight of the intrinsic advantages."""
    int_gamma: float = 0.99
    """Discount of the intrinsic stream (non-episodic: episode ends do not cut it)."""
    obs_clip: float = 5.0
    """Normalised observations are clipped to +-obs_clip before the RND networks."""
    predictor_proportion: float = 0.25
    """Share of each (shuffled) minibatch the predictor trains on. Burda et al.'s
    RND uses 0.25, so over 4 epochs the predictor sees about one pass of the data;
    it costs a quarter of the predictor's backward work and keeps the bonus from
    collapsing early."""


@struct.dataclass
class RunningMoments:
    """Running mean and variance (parallel update of Chan et al.)."""

    mean: jnp.ndarray
    var: jnp.ndarray
    count: jnp.ndarray  # ()

    @classmethod
    def zeros(cls, shape) -> RunningMoments:
        return cls(jnp.zeros(shape), jnp.ones(shape), jnp.float32(1e-4))

    def update(self, x: jnp.ndarray) -> RunningMoments:
        """Fold in a batch ``x`` (B, *shape)."""
        batch_mean, batch_var, n = x.mean(0), x.var(0), jnp.float32(x.shape[0])
        delta = batch_mean - self.mean
        total = self.count + n
        mean = self.mean + delta * n / total
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        return RunningMoments(mean, m2 / total, total)


@struct.dataclass
class RNDState:
    """What RND trains and tracks beside the actor-critic."""

    target: dict  # fixed random network
    predictor: dict
    obs_moments: RunningMoments  # of the observations the RND networks read
    return_moments: RunningMoments  # of the discounted intrinsic returns
    int_return: jnp.ndarray  # (N,) running discounted intrinsic return per env


@struct.dataclass
class RNDSteps:
    """Per-step RND data of a rollout, (T, N, ...)."""

    rnd_obs: jnp.ndarray  # normalised next observations
    int_reward: jnp.ndarray  # normalised intrinsic rewards


@struct.dataclass
class RNDBatch:
    ppo: Batch
    rnd_obs: jnp.ndarray  # (B, obs_dim) normalised next observations


class RNDLoss(struct.PyTreeNode):
    """PPO's loss terms plus the predictor's."""

    ppo: LossInfo
    predictor: jnp.ndarray

    def _asdict(self) -> dict:
        return {**self.ppo._asdict(), "predictor": self.predictor}


def rnd_network(cfg: RNDConfig) -> MLP:
    return MLP(cfg.rnd_hidden, 3, cfg.rnd_embedding, 1.0, activation=jax.nn.relu)


def novelty(target_params, predictor_params, net: MLP, obs: jnp.ndarray) -> jnp.ndarray:
    """(B,) predictor error on (already normalised) ``obs``: the raw intrinsic reward."""
    target = jax.lax.stop_gradient(net.apply(target_params, obs))
    return jnp.square(net.apply(predictor_params, obs) - target).mean(-1)


class PPORNDLearner(PPOFCLearner):
    """PPO-FC with an RND bonus; the actor-critic has two value streams."""

    value_streams = 2

    def __init__(self, env, config: RNDConfig, total_frames: int, vec=None):
        if not 0.0 < config.predictor_proportion <= 1.0:
            raise ValueError(
                f"predictor_proportion must be in (0, 1], got {config.predictor_proportion}"
            )
        self.rnd = rnd_network(config)
        super().__init__(env, config, total_frames, vec)

    def make_tx(self):
        clip = optax.clip_by_global_norm(self.config.max_grad_norm)
        group = optax.chain(clip, optax.scale_by_adam(eps=1e-5))
        return optax.multi_transform(
            {"ac": group, "predictor": group}, {"ac": "ac", "predictor": "predictor"}
        )

    def init_aux(self, key: jax.Array) -> RNDState:
        target_key, pred_key = jax.random.split(key)
        obs = jnp.zeros((1, self.vec.obs_dim))
        return RNDState(
            target=self.rnd.init(target_key, obs),
            predictor=self.rnd.init(pred_key, obs),
            obs_moments=RunningMoments.zeros((self.vec.obs_dim,)),
            return_moments=RunningMoments.zeros(()),
            int_return=jnp.zeros((self.vec.num_envs,)),
        )

    def trained(self, params, aux: RNDState) -> dict:
        return {"ac": params, "predictor": aux.predictor}

    def normalise(self, moments: RunningMoments, obs: jnp.ndarray) -> jnp.ndarray:
        clip = self.config.obs_clip
        return jnp.clip((obs - moments.mean) / jnp.sqrt(moments.var + 1e-8), -clip, clip)

    # -- skeleton hooks ---------------------------------------------------------------
    def step(self, state, runner, key):
        runner, data, stats = super().step(state, runner, key)
        # the observation after the step: for a finished episode, the next one's first
        # (the intrinsic stream is non-episodic, so that is the state that follows)
        return runner, data.replace(extras=runner.env_state.obs), stats

    def advantages(self, state, rollout: Rollout, last_value):
        cfg, h, aux = self.config, state.hyper, state.aux
        next_obs = rollout.extras  # (T, N, obs_dim)
        obs_moments = aux.obs_moments.update(next_obs.reshape(-1, next_obs.shape[-1]))
        rnd_obs = self.normalise(obs_moments, next_obs)
        raw = novelty(aux.target, aux.predictor, self.rnd, rnd_obs)  # (T, N)

        def discount(ret, r):
            ret = ret * cfg.int_gamma + r
            return ret, ret

        int_return, returns = jax.lax.scan(discount, aux.int_return, raw)
        return_moments = aux.return_moments.update(returns.reshape(-1))
        int_reward = cfg.int_reward_coef * raw / jnp.sqrt(return_moments.var + 1e-8)
        ext_adv, ext_targets = compute_gae(
            rollout.rewards,
            rollout.values[..., 0],
            rollout.dones,
            last_value[..., 0],
            h.gamma,
            h.gae_lambda,
        )
        never = jnp.zeros_like(rollout.dones)  # the intrinsic stream runs across episodes
        int_adv, int_targets = compute_gae(
            int_reward,
            rollout.values[..., 1],
            never,
            last_value[..., 1],
            cfg.int_gamma,
            h.gae_lambda,
        )
        aux = aux.replace(
            obs_moments=obs_moments, return_moments=return_moments, int_return=int_return
        )
        adv = cfg.ext_coef * ext_adv + cfg.int_coef * int_adv
        targets = jnp.stack([ext_targets, int_targets], axis=-1)
        rollout = rollout.replace(extras=RNDSteps(rnd_obs, int_reward))
        return state.replace(aux=aux), rollout, adv, targets

    def batch(self, state, rollout: Rollout, adv, targets):
        ppo = Batch(rollout.obs, rollout.actions, rollout.log_probs, rollout.values, adv, targets)
        return flatten_steps(RNDBatch(ppo, rollout.extras.rnd_obs))

    def trainable(self, state):
        return self.trained(state.params, state.aux), state.opt_state

    def learning_rates(self, state, lr):
        return {"ac": lr, "predictor": jnp.float32(self.config.rnd_lr)}

    def after_epochs(self, state, params, opt_state, batch, key):
        aux = state.aux.replace(predictor=params["predictor"])
        return state.replace(params=params["ac"], opt_state=opt_state, aux=aux)

    def loss(self, state, params, mb: RNDBatch):
        h = state.hyper
        logits, values = self.network.apply(params["ac"], mb.ppo.obs)
        total, info = ppo_loss(logits, values, mb.ppo, h.clip_eps, h.vf_coef, h.ent_coef)
        n = mb.rnd_obs.shape[0]
        part = mb.rnd_obs[: max(int(n * self.config.predictor_proportion), 1)]
        predictor = novelty(state.aux.target, params["predictor"], self.rnd, part).mean()
        return total + predictor, RNDLoss(info, predictor)

    def metrics(self, state, rollout: Rollout, stats) -> dict:
        return super().metrics(state, rollout, stats) | {
            "value_mean": rollout.values[..., 0].mean(),
            "intrinsic_value_mean": rollout.values[..., 1].mean(),
            "intrinsic_reward_mean": rollout.extras.int_reward.mean(),
        }


ALGORITHM = Algorithm(
    name="ppo-rnd",
    config_type=RNDConfig,
    presets={
        "paper": RNDConfig(**PPO_PAPER.to_dict()),
        "cpu": RNDConfig(**PPO_CPU.to_dict()),
        "smoke": RNDConfig(**PPO_SMOKE.to_dict()),
    },
    make_learner=PPORNDLearner,
    network_type=ActorCriticConfig,
    make_policy=actor_critic_policy,
)
