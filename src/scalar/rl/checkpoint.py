"""The one checkpoint writer: orbax items plus a versioned meta.json, written atomically.

Every checkpoint (a baseline's learner state, SCALAR's skill library) is a directory::

    meta.json     format version, the algorithm, its network and env config, anything else
    <item>/       one orbax pytree per item (``state``, ``params``)

A checkpoint rebuilds itself from the directory alone: ``load_policy`` reads the
algorithm from meta.json and asks the registry to turn the saved parameters into a
policy. Writes go to a uniquely named temporary sibling (fsynced) that is renamed into
place only when complete. Replacing an existing checkpoint moves the old one aside
first and deletes it only after the new one is in place; a reader that finds only
the moved-aside copy (a crash between the two renames) uses it.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import jax

FORMAT_VERSION = 2
META = "meta.json"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, or of an unknown format."""


def _checkpointer():
    import orbax.checkpoint as ocp

    return ocp.StandardCheckpointer()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _aside(path: Path) -> list[Path]:
    return sorted(path.parent.glob(f".old-{path.name}-*"))


def write_checkpoint(path: str | Path, items: dict[str, Any], meta: dict) -> Path:
    """Write ``items`` (name -> pytree of arrays) and ``meta`` to ``path`` atomically."""
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        ckpt = _checkpointer()
        for name, tree in items.items():
            ckpt.save(tmp / name, jax.device_get(tree))
        ckpt.wait_until_finished()
        with open(tmp / META, "w") as fh:
            json.dump({"format_version": FORMAT_VERSION, **meta}, fh, indent=2)
            fh.flush()
            os.fsync(fh.fileno())
        _fsync_dir(tmp)
        if path.exists():
            old = path.with_name(f".old-{path.name}-{uuid.uuid4().hex[:8]}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
        for stale in _aside(path):  # left by an earlier crash between the renames
            shutil.rmtree(stale, ignore_errors=True)
        _fsync_dir(path.parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def resolve(path: str | Path) -> Path:
    """``path``, or the copy moved aside by a write that crashed before finishing."""
    path = Path(path).absolute()
    if not path.exists():
        aside = _aside(path)
        if aside:
            return aside[-1]
    return path


def read_meta(path: str | Path) -> dict:
    """meta.json of a checkpoint, checked for completeness and format."""
    path = resolve(path)
    meta_file = path / META
    if not meta_file.is_file():
        raise CheckpointError(f"{path} is not a complete checkpoint ({META} missing)")
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{meta_file} is not valid JSON: {err}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{meta_file}: expected a JSON object")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format {meta.get('format_version')!r} is not supported "
            f"(this scalar reads format {FORMAT_VERSION})"
        )
    return meta


def read_item(path: str | Path, name: str) -> Any:
    """The pytree saved as ``name`` (nested dicts of arrays)."""
    item = resolve(path) / name
    if not item.is_dir():
        raise CheckpointError(f"{resolve(path)} is not a complete checkpoint ({name}/ missing)")
    try:
        return _checkpointer().restore(item)
    except Exception as err:  # orbax raises many types; report one clear line
        raise CheckpointError(f"{item}: could not read ({type(err).__name__}: {err})") from None


def state_dict(tree: Any) -> Any:
    """A learner state as nested dicts (what orbax stores), via flax serialization."""
    from flax import serialization

    return serialization.to_state_dict(tree)


def restore_into(template: Any, saved: Any, where: str) -> Any:
    """``saved`` (a state dict) poured into ``template``'s structure; checks every shape."""
    from flax import serialization

    try:
        restored = serialization.from_state_dict(template, saved)
    except (KeyError, ValueError, TypeError) as err:
        raise CheckpointError(f"{where}: saved state does not match this learner ({err})") from None
    for a, b in zip(jax.tree.leaves(template), jax.tree.leaves(restored)):
        if getattr(a, "shape", None) != getattr(b, "shape", None):
            raise CheckpointError(f"{where}: saved shapes {b.shape} differ from {a.shape}")
    return restored


def load_policy(path: str | Path):
    """(Policy, env config, meta) from a checkpoint directory, through the registry."""
    policy_of, params, env, meta = load_saved_policy(path)
    return policy_of(params), env, meta


def load_saved_policy(path: str | Path):
    """(policy_of, params, env config, meta): ``policy_of(params)`` is the Policy.

    Evaluation traces ``policy_of`` with the parameters as an argument, so every
    checkpoint of one network runs the same compiled program (parameters baked into
    the program as constants would compile anew per checkpoint)."""
    from scalar.algos import get_algorithm
    from scalar.envs.craftax import EnvConfig
    from scalar.rl.algorithm import UnknownAlgorithmError, config_from_dict

    meta = read_meta(path)
    try:
        algorithm = get_algorithm(meta.get("algo", "?"))
        if algorithm.make_policy is None or algorithm.network_type is None:
            raise CheckpointError(f"{path}: {algorithm.name} checkpoints hold no policy")
        network = config_from_dict(algorithm.network_type, meta.get("network"))
        env = config_from_dict(EnvConfig, EnvConfig.recorded(meta.get("env")))
    except (UnknownAlgorithmError, ValueError) as err:
        raise CheckpointError(f"{path}: {err}") from None
    params = read_item(path, "state")["params"]
    return (lambda p: algorithm.make_policy(network, p)), params, env, meta
