"""Policy checkpoints that rebuild themselves: orbax params + a versioned meta.json.

A checkpoint directory holds ``params/`` (orbax) and ``meta.json`` with the
format version, the network config and the env config, so ``load_policy`` needs
nothing but the directory. Writes go to a temporary sibling that is renamed into
place only when complete, so a crash never leaves a half checkpoint that looks whole.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import jax

from scalar.envs.craftax import EnvConfig
from scalar.rl.networks import NetworkConfig

FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, or of an unknown format."""


def _checkpointer():
    import orbax.checkpoint as ocp

    return ocp.StandardCheckpointer()


def save_policy(
    path: str | Path,
    params: Any,
    network: NetworkConfig,
    env: EnvConfig,
    extra: dict | None = None,
) -> Path:
    """Write params and metadata to ``path`` atomically; returns the final path."""
    path = Path(path).absolute()
    tmp = path.with_name(f".tmp-{path.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    ckpt = _checkpointer()
    ckpt.save(tmp / "params", jax.device_get(params))
    ckpt.wait_until_finished()
    meta = {
        "format_version": FORMAT_VERSION,
        "network": network.to_dict(),
        "env": asdict(env),
        **(extra or {}),
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2))
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


def read_meta(path: str | Path) -> dict:
    path = Path(path)
    meta_file = path / "meta.json"
    if not meta_file.is_file() or not (path / "params").is_dir():
        raise CheckpointError(f"{path} is not a complete checkpoint (meta.json or params/ missing)")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{meta_file} is not valid JSON: {err}") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format {meta.get('format_version')!r} is not supported "
            f"(this scalar reads format {FORMAT_VERSION})"
        )
    return meta


def load_policy(path: str | Path) -> tuple[NetworkConfig, EnvConfig, Any, dict]:
    """(network config, env config, params, meta) from a checkpoint directory."""
    meta = read_meta(path)
    network = NetworkConfig.from_dict(meta["network"])
    env = EnvConfig(**meta["env"])
    try:
        params = _checkpointer().restore(Path(path).absolute() / "params")
    except Exception as err:  # orbax raises many types; report one clear line
        raise CheckpointError(
            f"{path}: could not read params ({type(err).__name__}: {err})"
        ) from None
    return network, env, params, meta
