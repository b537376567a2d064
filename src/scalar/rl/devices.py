"""One run over several accelerators: the envs split over a 1-D device mesh.

The learner state is placed once (``PPOSkeleton.place``): every leaf of the env runner, whose
leading axis is the env axis, is sharded over the mesh's ``envs`` axis; everything else
(parameters, optimiser moments, keys, counters) is replicated. The jitted update then
runs as one SPMD program (XLA's partitioner, ``jax.sharding``): each device steps its
share of the envs and computes its share of every minibatch's loss, and the gradient of
the mean loss is reduced across devices, which averages it. On one device the placement
is the default one and the program is the same.
"""

from __future__ import annotations

from typing import Any

import jax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "envs"


def device_count(requested: int | None) -> int:
    """How many devices a run uses: ``requested`` (None or 0: all of them)."""
    available = jax.device_count()
    if requested is None or requested == 0:
        return available
    if not 1 <= requested <= available:
        raise ValueError(f"--devices {requested}: this machine has {available}")
    return requested


def env_mesh(devices: int | None, num_envs: int) -> Mesh:
    count = device_count(devices)
    if num_envs % count:
        raise ValueError(f"num_envs ({num_envs}) must divide over {count} devices")
    return Mesh(jax.devices()[:count], (AXIS,))


def split_and_whole(mesh: Mesh) -> tuple[NamedSharding, NamedSharding]:
    """(split over envs on the first axis, replicated) on ``mesh``."""
    return NamedSharding(mesh, PartitionSpec(AXIS)), NamedSharding(mesh, PartitionSpec())


def layout(tree: Any, mesh: Mesh, get_envs, put_envs) -> Any:
    """NamedShardings for ``tree``: the leaves of the subtree ``get_envs(tree)`` split
    on their first axis (put back with ``put_envs(tree, subtree)``), everything else
    replicated. A leaf of that subtree with no axis, or one that does not divide over
    the mesh, is replicated."""
    split, whole = split_and_whole(mesh)

    def env_leaf(leaf):
        shape = getattr(leaf, "shape", ())
        return split if len(shape) >= 1 and shape[0] % mesh.size == 0 else whole

    whole_tree = jax.tree.map(lambda _: whole, tree)
    return put_envs(whole_tree, jax.tree.map(env_leaf, get_envs(tree)))
