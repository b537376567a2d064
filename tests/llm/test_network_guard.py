"""The guard in conftest.py: loopback is allowed and recorded, anything else refused."""

from __future__ import annotations

import socket

import pytest

from scalar.llm import Message, OpenAIProvider, Request


def test_non_loopback_connections_are_refused(network_guard):
    with pytest.raises(RuntimeError, match="non-loopback"):
        socket.create_connection(("192.0.2.1", 80), timeout=0.1)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        with pytest.raises(RuntimeError, match="non-loopback"):
            sock.connect(("192.0.2.1", 80))
        with pytest.raises(RuntimeError, match="non-loopback"):
            sock.connect_ex(("198.51.100.7", 443))
    assert network_guard.blocked == ["192.0.2.1", "192.0.2.1", "198.51.100.7"]
    network_guard.blocked.clear()  # expected here; any other test would fail at teardown


def test_sdk_cannot_reach_the_real_api(network_guard):
    """The refusal is not an OSError, so neither the SDK nor our retries swallow it."""
    provider = OpenAIProvider("gpt-4o", api_key="sk-test-SECRET123", timeout_s=1.0)
    with pytest.raises(RuntimeError, match="non-loopback address .*api.openai.com"):
        provider.complete(Request(messages=(Message("user", "hi"),)))
    assert network_guard.blocked == ["api.openai.com"]
    network_guard.blocked.clear()


def test_loopback_is_recorded(openai_server, network_guard):
    with socket.create_connection(("127.0.0.1", openai_server.port), timeout=1.0):
        pass
    network_guard.assert_loopback_only()
    assert network_guard.connected == ["127.0.0.1"]
