"""Plain-Python evaluation of a skill's termination and reward, straight from its spec.

The compiled SkillTable must agree with these functions on every state; the
tests check that. Targets are exact rationals here, with no float slack.
"""

from __future__ import annotations

from collections.abc import Sequence

from scalar.skills.schema import (
    TERMINATION_SPARSE,
    SkillSpec,
    reward_of,
    termination_of,
)
from scalar.symbolic.registry import UNSEEN_DISTANCE, FactorRegistry


def reference_done(spec: SkillSpec, registry: FactorRegistry, z: Sequence[float], n: int) -> bool:
    """Whether every termination condition of ``spec`` at count n holds in z."""
    for cond in termination_of(spec):
        value, target = z[registry.index(cond.factor)], cond.target(n)
        if cond.op == "ge" and not value >= target:
            return False
        if cond.op == "le" and not value <= target:
            return False
        if cond.op == "eq" and value != target:
            return False
    return True


def reference_progress(
    registry: FactorRegistry, name: str, z_prev: Sequence[float], z: Sequence[float]
) -> float:
    """Change of a factor toward more of it; for a distance, toward the block, if both ends saw it."""
    i = registry.index(name)
    if registry[name].kind != "closest":
        return float(z[i] - z_prev[i])
    if z[i] >= UNSEEN_DISTANCE or z_prev[i] >= UNSEEN_DISTANCE:
        return 0.0
    return float(z_prev[i] - z[i])


def reference_reward(
    spec: SkillSpec,
    registry: FactorRegistry,
    z_prev: Sequence[float],
    z: Sequence[float],
    n: int,
    health_regain: bool = True,
) -> float:
    """sparse + (sparse == 0) * dense + health_penalty * health's change (a loss only,
    without ``health_regain``) + survival * the weighed needs restored - the drain's
    coefficient * the weighed needs drained."""
    reward = reward_of(spec)
    if reward.sparse == TERMINATION_SPARSE:
        fired = reference_done(spec, registry, z, n) and not reference_done(
            spec, registry, z_prev, n
        )
        sparse = 1.0 if fired else 0.0
    else:
        sparse = reference_progress(registry, reward.sparse, z_prev, z)
    dense = 0.0
    if reward.dense is not None and sparse == 0.0:
        dense = reward.dense.coefficient * reference_progress(
            registry, reward.dense.factor, z_prev, z
        )
    health = registry.index("intrinsic:health")
    change = z[health] - z_prev[health]
    if change > 0 and not health_regain:
        change = 0.0
    weighed = [f"intrinsic:{need}" for need in reward.weighed_needs()]
    changes = [z[registry.index(name)] - z_prev[registry.index(name)] for name in weighed]
    needs = reward.survival * sum(max(c, 0.0) for c in changes)
    needs += reward.drain() * sum(min(c, 0.0) for c in changes)
    return sparse + dense + reward.health_penalty * change + needs
