"""PPO-FC (paper Appendix D.3.1): feed-forward actor and critic towers, PPO on the
all-achievement reward. The whole update is the shared skeleton; this module only
says how the network acts and what it is trained on."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from scalar.envs.craftax import CraftaxEnv
from scalar.envs.vec import VecEnv, jitted_reset
from scalar.rl.algorithm import Algorithm, Policy, stateless
from scalar.rl.config import PPO_CPU, PPO_PAPER, PPO_SMOKE, PPOConfig
from scalar.rl.encoder import layout_name_for
from scalar.rl.networks import ActorCritic, ActorCriticConfig
from scalar.rl.ppo import ppo_loss
from scalar.rl.skeleton import (
    EpisodeStats,
    LearnerState,
    PPOHyper,
    PPOSkeleton,
    Rollout,
    Runner,
    sample_action,
)


def make_vec(env: CraftaxEnv | None, num_envs: int, vec=None):
    """The batched env a baseline trains on (``vec`` for tests' probe envs)."""
    if vec is None:
        if env is None:
            raise ValueError("give an env or a vec env")
        vec = VecEnv(env, num_envs)
    if vec.num_envs != num_envs:
        raise ValueError(f"vec env has {vec.num_envs} envs, config says {num_envs}")
    return vec


def episode_of(info) -> EpisodeStats:
    return EpisodeStats(info.done, info.episode_return, info.episode_length, info.achievements)


class PPOFCLearner(PPOSkeleton):
    """PPO-FC on a batched env. ``trace_count`` counts compilations of ``update``.

    ``vec`` defaults to our Craftax VecEnv; any object with the same ``reset``/``step``
    contract, ``num_envs``, ``obs_dim`` and ``num_actions`` works (tests use tiny
    probe environments whose right answer is known).
    """

    value_streams = 1

    def __init__(self, env: CraftaxEnv | None, config: PPOConfig, total_frames: int, vec=None):
        self.vec = make_vec(env, config.num_envs, vec)
        self.network_config = ActorCriticConfig(
            obs_dim=self.vec.obs_dim,
            num_actions=self.vec.num_actions,
            hidden=config.hidden,
            depth=config.depth,
            value_streams=self.value_streams,
            layout=layout_name_for(self.vec) if config.encoder == "structured" else None,
        )
        self.network = ActorCritic.from_config(self.network_config)
        self._reset_envs = jitted_reset(self.vec)
        super().__init__(config, total_frames)

    def init(self, key: jax.Array) -> LearnerState:
        net_key, env_key, aux_key, key = jax.random.split(key, 4)
        params = self.network.init(net_key, jnp.zeros((1, self.vec.obs_dim)))
        aux = self.init_aux(aux_key)
        return LearnerState(
            params=params,
            opt_state=self.tx.init(self.trained(params, aux)),
            runner=Runner(self._reset_envs(env_key)),
            hyper=PPOHyper.from_config(self.config),
            key=key,
            update_step=jnp.zeros((), jnp.int32),
            horizon=self.horizon(),
            aux=aux,
        )

    def init_aux(self, key: jax.Array):
        """Algorithm-specific state beside the actor-critic (none for PPO-FC)."""
        return ()

    def trained(self, params, aux):
        """What the optimiser trains, given the actor-critic params and ``aux``."""
        return params

    def step(self, state, runner: Runner, key):
        act_key, env_key = jax.random.split(key)
        obs = runner.env_state.obs
        logits, value = self.network.apply(state.params, obs)
        action, log_prob = sample_action(act_key, logits)
        env_state, info = self.vec.step(env_key, runner.env_state, action)
        data = Rollout(obs, action, log_prob, value, info.reward, info.done)
        return runner.replace(env_state=env_state), data, episode_of(info)

    def bootstrap(self, state, runner: Runner):
        return self.network.apply(state.params, runner.env_state.obs)[1]

    def loss(self, state, params, mb):
        h = state.hyper
        logits, values = self.network.apply(params, mb.obs)
        return ppo_loss(logits, values, mb, h.clip_eps, h.vf_coef, h.ent_coef)


def actor_critic_policy(network_config: ActorCriticConfig, params) -> Policy:
    """Sample actions from a saved actor-critic's policy."""
    network = ActorCritic.from_config(network_config)

    def act(key, obs):
        logits, _ = network.apply(params, obs)
        return jax.random.categorical(key, logits)

    return stateless(act)


ALGORITHM = Algorithm(
    name="ppo-fc",
    config_type=PPOConfig,
    presets={"paper": PPO_PAPER, "cpu": PPO_CPU, "smoke": PPO_SMOKE},
    make_learner=PPOFCLearner,
    network_type=ActorCriticConfig,
    make_policy=actor_critic_policy,
)
