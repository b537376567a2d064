"""JAX's persistent compilation cache, shared by the CLI, tests and benchmarks."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    return Path(os.environ.get("SCALAR_JAX_CACHE", Path.home() / ".cache" / "scalar" / "jax"))


def enable() -> Path | None:
    """Turn the cache on (idempotent); ``SCALAR_JAX_CACHE=off`` disables it."""
    if os.environ.get("SCALAR_JAX_CACHE") == "off":
        return None
    import jax

    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
