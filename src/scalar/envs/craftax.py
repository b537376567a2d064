"""Craftax-Classic and Craftax behind one interface (jittable, one env at a time).

Built on craftax's ``auto_reset=False`` symbolic envs; resets are the batch
wrapper's job (see ``scalar.envs.vec``). The policy observation is the Craftax
symbolic observation plus normalised offsets to the nearest K instances of every
block and mob type within a fixed L1 radius (paper Appendix D.1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property
from typing import NamedTuple

import jax
import jax.numpy as jnp

from scalar.envs.recipes import Recipes, RecipeTable, recipes_from_dict
from scalar.symbolic.nearest import (
    nearest_of_types,
    nearest_points,
    offsets_to_features,
    window_cells,
)
from scalar.symbolic.phi import phi_classic, phi_craftax
from scalar.symbolic.registry import ENV_NAMES, FactorRegistry, get_registry

CRAFTAX_IDS = {"classic": "Craftax-Classic-Symbolic-v1", "craftax": "Craftax-Symbolic-v1"}
OUT_OF_BOUNDS = 1  # BlockType.OUT_OF_BOUNDS in both variants


@dataclass(frozen=True)
class EnvConfig:
    """Static description of the environment; every field is fixed for a run."""

    name: str = "classic"
    """``classic`` (Craftax-Classic-Symbolic) or ``craftax`` (Craftax-Symbolic)."""
    radius: int = 12
    """L1 radius of the nearest-instance search around the player."""
    k_nearest: int = 2
    """How many nearest instances per block/mob type enter the observation."""
    reset_ratio: int = 16
    """Fresh worlds are generated in batches of one per this many envs (batch wrapper)."""
    reset_reserve: int = 4
    """A reserve of one fresh world per this many envs, refilled a batch at a time when
    it has room; 0: no reserve, a batch every step (Craftax_Baselines' optimistic
    resets). See ``scalar.envs.vec``."""
    recipes: Recipes | None = None
    """Crafting and placing recipes that differ from the game's (``scalar.envs.recipes``);
    None: the game's own. config.json holds them as ``Recipes.to_dict()``."""

    def __post_init__(self) -> None:
        if self.name not in ENV_NAMES:
            raise ValueError(f"unknown env {self.name!r}; choose one of {', '.join(ENV_NAMES)}")
        if self.radius < 1 or self.k_nearest < 1 or self.reset_ratio < 1:
            raise ValueError("radius, k_nearest and reset_ratio must be >= 1")
        if self.reset_reserve < 0:
            raise ValueError("reset_reserve must be >= 0")
        if self.recipes is not None and not isinstance(self.recipes, Recipes):
            # from config.json; a RecipeError (a ValueError) names the bad field
            object.__setattr__(self, "recipes", recipes_from_dict(self.recipes, self.name))

    @staticmethod
    def recorded(d):
        """config.json's env object with the fields older runs lack set to what they
        ran with: a run recorded before the reserve existed keeps optimistic resets,
        so that it resumes with the state it saved."""
        if isinstance(d, dict):
            d = {"reset_reserve": 0, **d}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> EnvConfig:
        """From config.json (see ``recorded``)."""
        return cls(**cls.recorded(d))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["recipes"] = self.recipes.to_dict() if self.recipes is not None else None
        return d

    @property
    def changed_recipes(self) -> bool:
        return self.recipes is not None and bool(self.recipes.changes)


class Observed(NamedTuple):
    """What the wrapper derives from one state: policy obs and symbolic z."""

    obs: jnp.ndarray  # (obs_dim,)
    z: jnp.ndarray  # (registry.size,)


class CraftaxEnv:
    """A Craftax variant with reset/step/observe. Hashable, so it can be a static arg."""

    def __init__(self, config: EnvConfig | None = None):
        self.config = config or EnvConfig()
        from craftax.craftax_env import make_craftax_env_from_name

        self._env = make_craftax_env_from_name(CRAFTAX_IDS[self.config.name], auto_reset=False)
        self.params = self._env.default_params
        self.registry: FactorRegistry = get_registry(self.config.name)
        self.classic = self.config.name == "classic"
        self._recipes = None
        if self.config.changed_recipes:
            if self.classic:
                from craftax.craftax_classic.constants import Action
                from craftax.craftax_classic.game_logic import craftax_step
            else:
                from craftax.craftax.constants import Action
                from craftax.craftax.game_logic import craftax_step
            ids = {a.name: a.value for a in Action}
            self._recipes = RecipeTable(self.config.recipes, self.name, ids, self.num_actions)
            self._noop = Action.NOOP.value
            self._game_step = craftax_step

    def __hash__(self) -> int:
        return hash(self.config)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CraftaxEnv) and other.config == self.config

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def num_actions(self) -> int:
        return self._env.num_actions

    @property
    def num_block_types(self) -> int:
        return len(self.registry.block_types)

    @property
    def num_mob_types(self) -> int:
        return len(self.registry.mob_types)

    @cached_property
    def base_obs_dim(self) -> int:
        return int(self._env.observation_space(self.params).shape[0])

    @property
    def feature_dim(self) -> int:
        return (self.num_block_types + self.num_mob_types) * self.config.k_nearest * 3

    @property
    def obs_dim(self) -> int:
        return self.base_obs_dim + self.feature_dim

    @property
    def max_timesteps(self) -> int:
        return int(self.params.max_timesteps)

    # -- dynamics ---------------------------------------------------------------------
    def reset(self, key: jax.Array):
        """(base_obs, state) of a fresh world."""
        return self._env.reset_env(key, self.params)

    def step(self, key: jax.Array, state, action: jax.Array):
        """(base_obs, state, reward, done); Craftax's all-achievement reward."""
        if self._recipes is not None:
            return self._step_changed(key, state, action)
        obs, state, reward, done, _ = self._env.step_env(key, state, action, self.params)
        return obs, state, reward.astype(jnp.float32), done

    def _step_changed(self, key, state, action):
        """Craftax's step with the changed recipes around it (see ``scalar.envs.recipes``);
        the observation is rendered once, from the corrected state."""
        table = self._recipes
        stepped, inventory = table.before(state, action, self._noop)
        state, reward = self._game_step(
            key, state, stepped, self.params, self._env.static_env_params
        )
        state = table.after(state, action, inventory)
        done = self._env.is_terminal(state, self.params)
        return self._env.get_obs(state), state, reward.astype(jnp.float32), done

    def achievements(self, state) -> jnp.ndarray:
        """(num_achievements,) bool, in registry order."""
        return state.achievements[jnp.asarray(self.registry.achievement_ids)]

    # -- features ---------------------------------------------------------------------
    def nearest(self, state):
        """Nearest instances: blocks (T, K, 2) + found, mobs (M, K, 2) + found."""
        cfg = self.config
        pos = state.player_position
        if self.classic:
            cells = window_cells(state.map, pos, cfg.radius, OUT_OF_BOUNDS)
            blocks, bfound = nearest_of_types(
                cells, self.num_block_types, cfg.radius, cfg.k_nearest
            )
            mob_sets = [state.zombies, state.cows, state.skeletons, state.arrows]
            mobs = [(m.position, m.mask) for m in mob_sets]
        else:
            level = state.player_level
            n_blocks = self.num_block_types - 4  # the last four types are items
            cells = window_cells(state.map[level], pos, cfg.radius, OUT_OF_BOUNDS)
            b, bf = nearest_of_types(cells, n_blocks, cfg.radius, cfg.k_nearest)
            items = window_cells(state.item_map[level], pos, cfg.radius, 0)
            it, itf = nearest_of_types(items, 5, cfg.radius, cfg.k_nearest)
            blocks = jnp.concatenate([b, it[1:]], axis=0)
            bfound = jnp.concatenate([bf, itf[1:]], axis=0)
            mob_sets = [state.melee_mobs, state.passive_mobs, state.ranged_mobs]
            mob_sets.append(state.mob_projectiles)
            mobs = [(m.position[level], m.mask[level]) for m in mob_sets]
        near = [nearest_points(pos, p, m, cfg.radius, cfg.k_nearest) for p, m in mobs]
        mob_offsets = jnp.stack([o for o, _ in near])
        mob_found = jnp.stack([f for _, f in near])
        return blocks, bfound, mob_offsets, mob_found

    def observe(self, base_obs: jnp.ndarray, state) -> Observed:
        """Policy observation (base obs + nearest offsets) and z = phi(state)."""
        blocks, bfound, mobs, mfound = self.nearest(state)
        r = self.config.radius
        obs = jnp.concatenate(
            [
                base_obs.astype(jnp.float32),
                offsets_to_features(blocks, bfound, r),
                offsets_to_features(mobs, mfound, r),
            ]
        )
        phi = phi_classic if self.classic else phi_craftax
        return Observed(obs=obs, z=phi(state, blocks, self.registry))


def make_env(name: str = "classic", **overrides) -> CraftaxEnv:
    """Build ``classic`` or ``craftax`` with optional EnvConfig overrides."""
    return CraftaxEnv(EnvConfig(name=name, **overrides))
