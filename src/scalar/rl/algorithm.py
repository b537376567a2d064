"""What an algorithm is, and the registry that names them.

An algorithm is one module under ``scalar.algos`` that defines ``ALGORITHM``, an
:class:`Algorithm`, plus one line in ``scalar.algos.REGISTRY``. Everything generic
(``scalar baseline ALGO``, ``scalar eval``, ``scalar resume``, checkpoint loading)
reads the entry, never the algorithm's name.

A learner (what ``Algorithm.make_learner`` returns) has:

- ``init(key) -> state`` and a jitted ``update(state) -> (state, metrics)``;
- ``derived``: the sizes computed once from the config and the frame budget;
- ``network_config``: a frozen dataclass that rebuilds the policy network;
- ``trace_count``: how many times ``update`` was traced (the retrace guard).

A :class:`Policy` is what evaluation runs: a carry (a recurrent state, or nothing)
goes in and out of every step.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class Policy(NamedTuple):
    """A saved policy as evaluation runs it.

    ``init(num_envs)`` gives the carry of fresh episodes; ``act(key, obs, carry)``
    returns (actions (N,), carry). Feed-forward policies carry ``()``.
    """

    init: Callable[[int], Any]
    act: Callable[[jax.Array, jnp.ndarray, Any], tuple[jnp.ndarray, Any]]


def stateless(act: Callable[[jax.Array, jnp.ndarray], jnp.ndarray]) -> Policy:
    """A Policy from a feed-forward ``act(key, obs) -> actions``."""
    return Policy(init=lambda n: (), act=lambda key, obs, carry: (act(key, obs), carry))


@dataclass(frozen=True)
class RegistryEntry:
    """A line of ``scalar.algos.REGISTRY``: where the algorithm lives and what it is.

    ``kind`` says which host loop runs it: ``baseline`` (the generic loop in
    ``scalar.experiments.baseline``, one learner for the whole budget) or ``skills``
    (SCALAR's curriculum). Known without importing the module, so ``--help`` is fast.
    """

    module: str
    kind: str
    summary: str


@dataclass(frozen=True)
class Algorithm:
    """What an algorithm module exports as ``ALGORITHM``: how to configure, train,
    checkpoint and evaluate it. Generic code reads these fields, never the name."""

    name: str
    """CLI name, e.g. ``ppo-fc`` (the registry key)."""
    config_type: type
    """Frozen dataclass of the algorithm's hyperparameters."""
    presets: Mapping[str, Any]
    """``paper`` (the paper's values) and ``cpu`` (a 2-core laptop), at least."""
    make_learner: Callable[..., Any] | None = None
    """(env, config, total_frames) -> learner; baselines only."""
    network_type: type | None = None
    """Dataclass stored in checkpoints that ``make_policy`` takes back."""
    make_policy: Callable[[Any, Any], Policy] | None = None
    """(network_config, params) -> Policy, for evaluation from a checkpoint."""
    checkpoint: str = "state"
    """What a checkpoint holds: ``state`` (the whole learner state but the envs, so a
    run resumes exactly) or ``library`` (SCALAR's skill library)."""

    def preset(self, name: str, **overrides) -> Any:
        """A named preset with field overrides (None values ignored); ValueError if bad."""
        if name not in self.presets:
            raise ValueError(
                f"{self.name}: unknown preset {name!r}; choose one of {', '.join(self.presets)}"
            )
        return apply_overrides(self.presets[name], overrides)


def config_fields(config_type: type) -> dict[str, type]:
    """Field name -> resolved type of a config dataclass."""
    hints = typing.get_type_hints(config_type)
    return {f.name: hints[f.name] for f in dataclasses.fields(config_type)}


def apply_overrides(config: Any, overrides: Mapping[str, Any]) -> Any:
    """``config`` with ``overrides`` (None values ignored); unknown fields are a ValueError."""
    fields = config_fields(type(config))
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown setting {unknown[0]!r} for {type(config).__name__}; "
            f"known: {', '.join(sorted(fields))}"
        )
    return dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None})


def parse_setting(config_type: type, item: str) -> tuple[str, Any]:
    """``key=value`` (from ``--set``) typed by the config field; ValueError names the problem."""
    key, sep, raw = item.partition("=")
    key = key.strip().replace("-", "_")
    fields = config_fields(config_type)
    if not sep or not key:
        raise ValueError(f"--set {item!r}: expected KEY=VALUE")
    if key not in fields:
        raise ValueError(
            f"--set {item!r}: {config_type.__name__} has no field {key!r}; "
            f"known: {', '.join(sorted(fields))}"
        )
    kind = fields[key]
    raw = raw.strip()
    try:
        if kind is bool:
            lowered = raw.lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return key, lowered in ("true", "1", "yes")
        if kind is int:
            return key, int(raw)
        if kind is float:
            value = float(raw)
            if not math.isfinite(value):
                raise ValueError(f"--set {item!r}: {key} must be a finite number")
            return key, value
    except ValueError as err:
        if "finite" in str(err):
            raise
        raise ValueError(f"--set {item!r}: {key} must be a {kind.__name__}") from None
    return key, raw


def config_to_dict(config: Any) -> dict:
    return dataclasses.asdict(config)


def config_from_dict(config_type: type, data: Mapping[str, Any]) -> Any:
    """Rebuild a config dataclass from config.json; a wrong or unknown field is a ValueError."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{config_type.__name__}: expected an object, got {type(data).__name__}")
    fields = config_fields(config_type)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{config_type.__name__}: unknown field {unknown[0]!r}")
    try:
        return config_type(**data)
    except TypeError as err:
        raise ValueError(f"{config_type.__name__}: {err}") from None


class UnknownAlgorithmError(ValueError):
    """An algorithm name that is not in the registry."""


def load_algorithm(entry: RegistryEntry) -> Algorithm:
    """The ``ALGORITHM`` of an entry's module (imported on first use)."""
    algorithm = getattr(importlib.import_module(entry.module), "ALGORITHM", None)
    if not isinstance(algorithm, Algorithm):
        raise TypeError(f"{entry.module} defines no ALGORITHM")
    return algorithm
