"""Shared fixtures: compiled Craftax functions are built once per session."""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import jax  # noqa: E402
import pytest  # noqa: E402

from scalar import jaxcache  # noqa: E402

jaxcache.enable()


@pytest.fixture(scope="session")
def classic_env():
    from scalar.envs.craftax import make_env

    return make_env("classic")


@pytest.fixture(scope="session")
def craftax_env():
    from scalar.envs.craftax import make_env

    return make_env("craftax")


@pytest.fixture(scope="session")
def classic_reset(classic_env):
    """A jitted single-env reset -> (base_obs, state)."""
    return jax.jit(classic_env.reset)


@pytest.fixture(scope="session")
def classic_observe(classic_env):
    return jax.jit(classic_env.observe)


@pytest.fixture(scope="session")
def craftax_reset(craftax_env):
    return jax.jit(craftax_env.reset)


@pytest.fixture(scope="session")
def craftax_observe(craftax_env):
    return jax.jit(craftax_env.observe)


@pytest.fixture(scope="session")
def invoke():
    """Runs the ``scalar plan`` / ``scalar kb`` commands in-process: invoke(*args)."""
    import typer
    from typer.testing import CliRunner

    from scalar.cli.skills_cli import register

    app = typer.Typer()
    register(app)
    runner = CliRunner()
    return lambda *args: runner.invoke(app, list(args))
