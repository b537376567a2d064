"""Compile skill specs into a SkillTable: fixed-shape arrays read by jittable functions.

Termination and reward are data. Each skill row holds up to C conditions
``z[factor] op a*n + b`` (op one of GE, LE, EQ; OP_NONE pads), a sparse reward
(progress of one factor, or the edge of the termination), an optional dense
factor times a coefficient <= 0.01, a health coefficient (a point of health lost costs
it, a point regained pays it back), survival
coefficients on the needs restored and drained (food, drink, energy) and the
skill's discount (the least gamma its steps get; 0: the run's). The
table is padded to K rows with a ``valid`` mask, so adding, refining or
reordering skills changes array *values*, never shapes: a jitted caller that
takes the table as an argument compiles once.

Progress of a factor is ``z - z_prev``, except ``closest:`` distances where a
decrease is progress; steps where either end is unseen (UNSEEN_DISTANCE) give
no distance progress, so a block coming into view is not a reward.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from scalar.skills.schema import (
    MAX_CONJUNCTS,
    NEED_NAMES,
    SURVIVAL_NEEDS,
    TERMINATION_SPARSE,
    SkillSpec,
    reward_of,
    termination_of,
)
from scalar.symbolic.registry import UNSEEN_DISTANCE, FactorRegistry

DEFAULT_MAX_SKILLS = 64
"""K_max: rows of a SkillTable unless the caller asks for another size."""

OP_NONE, OP_GE, OP_LE, OP_EQ = -1, 0, 1, 2
OP_CODES = {"ge": OP_GE, "le": OP_LE, "eq": OP_EQ}

SPARSE_FACTOR, SPARSE_TERMINATION = 0, 1

TARGET_SLACK = 1e-4
"""Comparisons allow this much float32 error, so decimal coefficients agree with exact maths."""


@struct.dataclass
class SkillTable:
    """Skills 0..K-1 as arrays; row i is the i-th spec given to :func:`compile_skills`."""

    valid: jax.Array  # (K,) bool: rows past the library are padding
    cond_factor: jax.Array  # (K, C) int32 index into z
    cond_op: jax.Array  # (K, C) int32 OP_* code; OP_NONE is always true
    cond_a: jax.Array  # (K, C) float32 target slope (per n)
    cond_b: jax.Array  # (K, C) float32 target offset
    sparse_kind: jax.Array  # (K,) int32 SPARSE_FACTOR or SPARSE_TERMINATION
    sparse_factor: jax.Array  # (K,) int32
    sparse_sign: jax.Array  # (K,) float32: +1, or -1 for distances
    sparse_masked: jax.Array  # (K,) bool: distance factor, ignore unseen
    dense_factor: jax.Array  # (K,) int32
    dense_coef: jax.Array  # (K,) float32: 0 means no dense term
    dense_sign: jax.Array  # (K,) float32
    dense_masked: jax.Array  # (K,) bool
    health_factor: jax.Array  # (K,) int32 index of intrinsic:health
    health_coef: jax.Array  # (K,) float32 reward lost per health point lost
    health_gain_coef: jax.Array  # (K,) float32 reward per health point regained
    need_factors: jax.Array  # (len(SURVIVAL_NEEDS),) int32 indices of food, drink, energy
    survival_coef: jax.Array  # (K, len(SURVIVAL_NEEDS)) float32 reward per point restored
    drain_coef: jax.Array  # (K, len(SURVIVAL_NEEDS)) float32 reward lost per point drained
    discount: jax.Array  # (K,) float32 the least gamma of the skill's steps; 0: the run's

    @property
    def max_skills(self) -> int:
        return int(self.valid.shape[0])

    @property
    def max_conjuncts(self) -> int:
        return int(self.cond_op.shape[1])


def _direction(registry: FactorRegistry, name: str) -> tuple[float, bool]:
    """(sign, masked) of a factor's progress: distances shrink when progress is made."""
    is_distance = registry[name].kind == "closest"
    return (-1.0 if is_distance else 1.0), is_distance


def _fill_row(
    arrays: dict[str, np.ndarray],
    row: int,
    spec: SkillSpec,
    registry: FactorRegistry,
    health_regain: bool = True,
) -> None:
    conditions = termination_of(spec)
    if len(conditions) > arrays["cond_op"].shape[1]:
        raise ValueError(f"{spec.skill_name!r} has {len(conditions)} termination conditions")
    for j, cond in enumerate(conditions):
        arrays["cond_factor"][row, j] = registry.index(cond.factor)
        arrays["cond_op"][row, j] = OP_CODES[cond.op]
        arrays["cond_a"][row, j] = float(cond.target.a)
        arrays["cond_b"][row, j] = float(cond.target.b)
    reward = reward_of(spec)
    if reward.sparse == TERMINATION_SPARSE:
        arrays["sparse_kind"][row] = SPARSE_TERMINATION
    else:
        arrays["sparse_factor"][row] = registry.index(reward.sparse)
        arrays["sparse_sign"][row], arrays["sparse_masked"][row] = _direction(
            registry, reward.sparse
        )
    if reward.dense is not None:
        arrays["dense_factor"][row] = registry.index(reward.dense.factor)
        arrays["dense_coef"][row] = reward.dense.coefficient
        arrays["dense_sign"][row], arrays["dense_masked"][row] = _direction(
            registry, reward.dense.factor
        )
    arrays["health_coef"][row] = reward.health_penalty
    arrays["health_gain_coef"][row] = reward.health_penalty if health_regain else 0.0
    weighed = reward.weighed_needs()
    arrays["survival_coef"][row] = [reward.survival * (n in weighed) for n in NEED_NAMES]
    arrays["drain_coef"][row] = [reward.drain() * (n in weighed) for n in NEED_NAMES]
    arrays["discount"][row] = 0.0 if reward.discount is None else reward.discount
    arrays["valid"][row] = True


def compile_skills(
    specs: Sequence[SkillSpec],
    registry: FactorRegistry,
    max_skills: int = DEFAULT_MAX_SKILLS,
    max_conjuncts: int = MAX_CONJUNCTS,
    health_regain: bool = True,
) -> SkillTable:
    """Pack ``specs`` (skill id = position) into a SkillTable of K = ``max_skills`` rows.

    ``health_regain``: each point of health regained pays back what losing it cost, as
    Craftax's own reward and the authors' ``health_penalty`` do (negative on a loss,
    positive on a regain). False: losses only, what runs made before it trained with.
    """
    if len(specs) > max_skills:
        raise ValueError(f"{len(specs)} skills do not fit a table of {max_skills}")
    k, c = max_skills, max_conjuncts
    arrays = {
        "valid": np.zeros(k, bool),
        "cond_factor": np.zeros((k, c), np.int32),
        "cond_op": np.full((k, c), OP_NONE, np.int32),
        "cond_a": np.zeros((k, c), np.float32),
        "cond_b": np.zeros((k, c), np.float32),
        "sparse_kind": np.full(k, SPARSE_FACTOR, np.int32),
        "sparse_factor": np.zeros(k, np.int32),
        "sparse_sign": np.ones(k, np.float32),
        "sparse_masked": np.zeros(k, bool),
        "dense_factor": np.zeros(k, np.int32),
        "dense_coef": np.zeros(k, np.float32),
        "dense_sign": np.ones(k, np.float32),
        "dense_masked": np.zeros(k, bool),
        "health_factor": np.full(k, registry.index("intrinsic:health"), np.int32),
        "health_coef": np.zeros(k, np.float32),
        "health_gain_coef": np.zeros(k, np.float32),
        "need_factors": np.array([registry.index(name) for name in SURVIVAL_NEEDS], np.int32),
        "survival_coef": np.zeros((k, len(SURVIVAL_NEEDS)), np.float32),
        "drain_coef": np.zeros((k, len(SURVIVAL_NEEDS)), np.float32),
        "discount": np.zeros(k, np.float32),
    }
    for row, spec in enumerate(specs):
        _fill_row(arrays, row, spec, registry, health_regain)
    return SkillTable(**{name: jnp.asarray(value) for name, value in arrays.items()})


def step_discount(table: SkillTable, skill_id: jax.Array, default: jax.Array) -> jax.Array:
    """The discount of each step, shaped like ``skill_id``: ``default`` (the run's gamma),
    raised to the acting skill's ``reward.discount`` where that is higher (a skill's
    discount lengthens its horizon, never shortens the run's: SCALAR-TRXL runs at
    0.999). Padding rows and ids outside the table get ``default``."""
    row, inside = _row(table, skill_id)
    default = jnp.asarray(default, jnp.float32)
    return jnp.where(inside, jnp.maximum(table.discount[row], default), default)


def skill_index(specs: Sequence[SkillSpec]) -> dict[str, int]:
    """Skill name -> id (row) in a table compiled from ``specs``."""
    return {spec.skill_name: i for i, spec in enumerate(specs)}


def _row(table: SkillTable, skill_id: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(clamped id, whether the id names a real skill)."""
    skill_id = jnp.asarray(skill_id, jnp.int32)
    inside = (skill_id >= 0) & (skill_id < table.max_skills)
    safe = jnp.clip(skill_id, 0, table.max_skills - 1)
    return safe, inside & table.valid[safe]


def conditions_hold(
    table: SkillTable, skill_id: jax.Array, z: jax.Array, n: jax.Array
) -> jax.Array:
    """All termination conditions of the skill at count n hold in z (ignores ``valid``)."""
    row, _ = _row(table, skill_id)
    value = z[table.cond_factor[row]]  # (C,)
    target = table.cond_a[row] * jnp.asarray(n, jnp.float32) + table.cond_b[row]
    op = table.cond_op[row]
    ok = jnp.where(op == OP_GE, value >= target - TARGET_SLACK, True)
    ok = jnp.where(op == OP_LE, value <= target + TARGET_SLACK, ok)
    ok = jnp.where(op == OP_EQ, jnp.abs(value - target) <= TARGET_SLACK, ok)
    return jnp.all(ok)


def skill_done(table: SkillTable, skill_id: jax.Array, z: jax.Array, n: jax.Array) -> jax.Array:
    """Termination: the skill's conditions hold in z (False for padding rows)."""
    _, valid = _row(table, skill_id)
    return valid & conditions_hold(table, skill_id, z, n)


def _progress(
    z_prev: jax.Array, z: jax.Array, index: jax.Array, sign: jax.Array, masked: jax.Array
) -> jax.Array:
    delta = (z[index] - z_prev[index]) * sign
    seen = (z[index] < UNSEEN_DISTANCE) & (z_prev[index] < UNSEEN_DISTANCE)
    return jnp.where(masked & ~seen, 0.0, delta)


def skill_reward(
    table: SkillTable, skill_id: jax.Array, z_prev: jax.Array, z: jax.Array, n: jax.Array
) -> jax.Array:
    """sparse + (sparse == 0) * dense - health_coef * health lost + health_gain_coef *
    health regained + survival_coef * the needs restored - drain_coef * the needs drained
    (0 for padding rows)."""
    row, valid = _row(table, skill_id)
    edge = conditions_hold(table, row, z, n) & ~conditions_hold(table, row, z_prev, n)
    by_factor = _progress(
        z_prev, z, table.sparse_factor[row], table.sparse_sign[row], table.sparse_masked[row]
    )
    sparse = jnp.where(
        table.sparse_kind[row] == SPARSE_TERMINATION, edge.astype(jnp.float32), by_factor
    )
    dense = table.dense_coef[row] * _progress(
        z_prev, z, table.dense_factor[row], table.dense_sign[row], table.dense_masked[row]
    )
    health = table.health_factor[row]
    change = z[health] - z_prev[health]
    needs = z[table.need_factors] - z_prev[table.need_factors]  # (len(SURVIVAL_NEEDS),)
    health_term = jnp.where(
        change < 0, table.health_coef[row] * change, table.health_gain_coef[row] * change
    )
    reward = sparse + (sparse == 0.0) * dense + health_term
    restored, drained = jnp.maximum(needs, 0.0), jnp.minimum(needs, 0.0)
    reward = reward + jnp.dot(table.survival_coef[row], restored)
    reward = reward + jnp.dot(table.drain_coef[row], drained)
    return jnp.where(valid, reward, 0.0).astype(jnp.float32)
