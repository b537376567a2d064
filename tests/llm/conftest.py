"""LLM tests never leave the machine: a guard refuses every non-loopback connection.

The autouse ``network_guard`` patches ``socket.socket.connect``/``connect_ex`` and
``socket.create_connection``: a loopback address (127.0.0.0/8, ::1, ``localhost``) is
recorded and allowed, anything else is recorded as blocked and refused, and the test
fails at teardown. Provider credentials and endpoints are removed from the environment
so no test can pick up a real key. ``openai_server`` is a scripted local server.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Iterator
from typing import Any

import pytest
from server import ScriptedOpenAIServer

_ENV_VARS = (
    "OPENAI_API_KEY",
    "OPENAI_BASE_URL",
    "OPENAI_ORG_ID",
    "OPENAI_PROJECT_ID",
    "ANTHROPIC_API_KEY",
    "ANTHROPIC_AUTH_TOKEN",
    "ANTHROPIC_BASE_URL",
    "HTTP_PROXY",
    "HTTPS_PROXY",
    "ALL_PROXY",
    "http_proxy",
    "https_proxy",
    "all_proxy",
)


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
    for name in _ENV_VARS:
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


@pytest.fixture
def openai_server() -> Iterator[ScriptedOpenAIServer]:
    server = ScriptedOpenAIServer().start()
    try:
        yield server
    finally:
        server.close()
