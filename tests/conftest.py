"""Shared fixtures: compiled Craftax functions are built once per session; a network guard
for every test; probe environments whose right answers are known.

The autouse ``network_guard`` patches ``socket.socket.connect``/``connect_ex`` and
``socket.create_connection``: a loopback address (127.0.0.0/8, ::1, ``localhost``) is
recorded and allowed, anything else is recorded as blocked and refused, and the test
fails at teardown. Every provider's credentials and endpoints (from the provider
registry) are removed from the environment, so no test can pick up a real key.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
# Tests run tiny programs a few updates long: XLA's optimisation passes cost them more
# compile time than they save in running (a tiny SCALAR update compiles in 34 s instead
# of 59 s), and the CLI processes the tests start inherit the setting. Benchmarks and
# real runs keep every optimisation. SCALAR_TEST_OPTIMIZE=1 turns them back on.
if os.environ.get("SCALAR_TEST_OPTIMIZE") != "1":
    os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# Every program goes to the persistent cache, sub-second ones too: a test's eager ops and
# small jits recur in the other worker and in every CLI process a test starts.
os.environ.setdefault("SCALAR_JAX_CACHE_MIN_SECS", "0")

import ipaddress  # noqa: E402
import socket  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from typing import Any  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402
from flax import struct  # noqa: E402

from scalar import jaxcache  # noqa: E402
from scalar.envs.vec import StepInfo  # noqa: E402
from scalar.llm.registry import provider_env_vars  # noqa: E402

jaxcache.enable()

_PROXY_VARS = ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy")


class NetworkBlocked(RuntimeError):
    """A test tried to reach a non-loopback address."""


def is_loopback(host: Any) -> bool:
    if not isinstance(host, str):
        return False
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


class NetworkGuard:
    """Every address a test connected to (``connected``) and every refusal (``blocked``)."""

    def __init__(self) -> None:
        self.connected: list[str] = []
        self.blocked: list[str] = []

    def check(self, address: Any) -> None:
        if isinstance(address, str | bytes):  # AF_UNIX path: local by definition
            self.connected.append(str(address))
            return
        host = address[0] if isinstance(address, tuple) and address else address
        if is_loopback(host):
            self.connected.append(str(host))
            return
        self.blocked.append(str(host))
        raise NetworkBlocked(f"test tried to connect to non-loopback address {address!r}")

    def assert_loopback_only(self) -> None:
        assert not self.blocked, f"non-loopback connections attempted: {self.blocked}"
        assert all(is_loopback(h) or h.startswith("/") for h in self.connected), self.connected


@pytest.fixture(autouse=True)
def network_guard(monkeypatch: pytest.MonkeyPatch) -> Iterator[NetworkGuard]:
    for name in (*provider_env_vars(), *_PROXY_VARS):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NO_PROXY", "*")
    guard = NetworkGuard()
    real_connect = socket.socket.connect
    real_connect_ex = socket.socket.connect_ex
    real_create_connection = socket.create_connection

    def connect(self: socket.socket, address: Any) -> None:
        guard.check(address)
        return real_connect(self, address)

    def connect_ex(self: socket.socket, address: Any) -> int:
        guard.check(address)
        return real_connect_ex(self, address)

    def create_connection(address: Any, *args: Any, **kwargs: Any) -> socket.socket:
        if not is_loopback(address[0]):
            guard.check(address)  # records and raises
        return real_create_connection(address, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket.socket, "connect_ex", connect_ex)
    monkeypatch.setattr(socket, "create_connection", create_connection)
    yield guard
    assert not guard.blocked, f"a test tried to leave loopback: {guard.blocked}"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Files this test's compilations under its id (SCALAR_COMPILE_REPORT, jaxcache)."""
    jaxcache.label = item.nodeid
    return (yield)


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


# -- probe environments: tiny vectorised envs whose right answer is known ------------------


@struct.dataclass
class ProbeState:
    obs: jnp.ndarray  # (N, obs_dim)
    context: jnp.ndarray  # (N,)
    episode_return: jnp.ndarray
    episode_length: jnp.ndarray


class ContextBandit:
    """Observe a one-hot context c; reward 1 for action c, else 0; one-step episodes."""

    def __init__(self, num_envs: int, arms: int = 4):
        self.num_envs, self.obs_dim, self.num_actions = num_envs, arms, arms

    def _state(self, key, ep_return, ep_length):
        c = jax.random.randint(key, (self.num_envs,), 0, self.num_actions)
        return ProbeState(jax.nn.one_hot(c, self.obs_dim), c, ep_return, ep_length)

    def reset(self, key):
        z = jnp.zeros(self.num_envs)
        return self._state(key, z, z.astype(jnp.int32))

    def step(self, key, state, actions):
        reward = (actions == state.context).astype(jnp.float32)
        done = jnp.ones(self.num_envs, bool)
        z = jnp.zeros((self.num_envs, 1))
        info = StepInfo(
            reward, done, z, z, reward, jnp.ones(self.num_envs, jnp.int32), (reward > 0)[:, None]
        )
        zero = jnp.zeros(self.num_envs)
        return self._state(key, zero, zero.astype(jnp.int32)), info


class ConstantReward:
    """Reward 1 every step and no episode end: the value should approach 1 / (1 - gamma)."""

    def __init__(self, num_envs: int):
        self.num_envs, self.obs_dim, self.num_actions = num_envs, 1, 2

    def reset(self, key):
        n = self.num_envs
        return ProbeState(
            jnp.ones((n, 1)), jnp.zeros(n, jnp.int32), jnp.zeros(n), jnp.zeros(n, jnp.int32)
        )

    def step(self, key, state, actions):
        n = self.num_envs
        z = jnp.zeros((n, 1))
        info = StepInfo(
            jnp.ones(n),
            jnp.zeros(n, bool),
            z,
            z,
            jnp.zeros(n),
            jnp.zeros(n, jnp.int32),
            jnp.zeros((n, 1), bool),
        )
        return state, info


@pytest.fixture
def context_bandit():
    return ContextBandit


@pytest.fixture
def constant_reward():
    return ConstantReward


class DelayedRecall:
    """A cue (one of two) is shown at t = 0 only; at t = ``delay`` the action that names
    the cue earns 1 and the episode ends. Memory is the only way past 0.5 per episode."""

    def __init__(self, num_envs: int, delay: int = 4):
        self.num_envs, self.delay, self.obs_dim, self.num_actions = num_envs, delay, 3, 2

    def _obs(self, cue, t):
        shown = jax.nn.one_hot(cue, 2) * (t == 0)[:, None]
        return jnp.concatenate([shown, (t == self.delay)[:, None].astype(jnp.float32)], -1)

    def _fresh(self, key, n):
        cue = jax.random.randint(key, (n,), 0, 2)
        t = jnp.zeros(n, jnp.int32)
        return ProbeState(self._obs(cue, t), cue, jnp.zeros(n), t)

    def reset(self, key):
        return self._fresh(key, self.num_envs)

    def step(self, key, state, actions):
        t = state.episode_length
        done = t == self.delay
        reward = (done & (actions == state.context)).astype(jnp.float32)
        n = self.num_envs
        z = jnp.zeros((n, 1))
        info = StepInfo(
            reward, done, z, z, state.episode_return + reward, t + 1, (reward > 0)[:, None]
        )
        fresh = self._fresh(key, n)
        cue = jnp.where(done, fresh.context, state.context)
        t_next = jnp.where(done, 0, t + 1)
        ret = jnp.where(done, 0.0, state.episode_return + reward)
        return ProbeState(self._obs(cue, t_next), cue, ret, t_next), info


@pytest.fixture
def delayed_recall():
    return DelayedRecall


def recall_score(policy, num_envs: int = 256) -> float:
    """Mean reward per episode of a saved ``policy`` (scalar.rl.algorithm.Policy) on
    DelayedRecall, its carry threaded through every step: 1 with memory, 0.5 without."""
    env = DelayedRecall(num_envs)
    probe = env.reset(jax.random.PRNGKey(5))
    carry, total = policy.init(num_envs), 0.0
    for t in range(env.delay + 1):
        actions, carry = policy.act(jax.random.PRNGKey(t), probe.obs, carry)
        probe, info = env.step(jax.random.PRNGKey(100 + t), probe, actions)
        total += float(info.reward.mean())
    return total


@pytest.fixture
def recall():
    return recall_score
