"""``openai_server``: a scripted OpenAI-compatible server on 127.0.0.1 (the network guard
that keeps every test on loopback lives in tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from server import ScriptedOpenAIServer


@pytest.fixture
def openai_server() -> Iterator[ScriptedOpenAIServer]:
    server = ScriptedOpenAIServer().start()
    try:
        yield server
    finally:
        server.close()
