"""A scripted, local OpenAI-compatible (and Anthropic-shaped) HTTP server for tests.

The real ``openai``/``anthropic`` SDKs talk to it over loopback, so the providers'
request building, response parsing and error mapping are tested for real, without a
network. Each request takes the next scripted reply: content (wrapped in a proper
``chat.completion`` or Anthropic ``message`` body, by path), a raw status and body, a
malformed body, or a stall longer than the client's timeout. Every request is recorded.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

CHAT_PATHS = ("/v1/chat/completions", "/chat/completions")
MESSAGES_PATHS = ("/v1/messages", "/messages")


@dataclass
class Scripted:
    """One scripted reply. ``content`` is wrapped in the API's JSON shape; otherwise
    ``status``/``body``/``headers`` are sent as they are. ``stall_s`` waits first."""

    content: str | None = None
    status: int = 200
    body: bytes = b""
    headers: dict[str, str] = field(default_factory=dict)
    usage: tuple[int, int] = (11, 7)
    stall_s: float = 0.0


def chat_completion(content: str, model: str, usage: tuple[int, int]) -> dict[str, Any]:
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 0,
        "model": model,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": content},
                "finish_reason": "stop",
            }
        ],
        "usage": {
            "prompt_tokens": usage[0],
            "completion_tokens": usage[1],
            "total_tokens": usage[0] + usage[1],
        },
    }


def anthropic_message(content: str, model: str, usage: tuple[int, int]) -> dict[str, Any]:
    return {
        "id": "msg_test",
        "type": "message",
        "role": "assistant",
        "model": model,
        "content": [{"type": "text", "text": content}],
        "stop_reason": "end_turn",
        "stop_sequence": None,
        "usage": {"input_tokens": usage[0], "output_tokens": usage[1]},
    }


class ScriptedOpenAIServer:
    """``ThreadingHTTPServer`` on 127.0.0.1, port 0, in a daemon thread.

    ``base_url`` is for the openai SDK (``.../v1``); ``root_url`` for the anthropic SDK.
    ``requests`` holds every request as ``{"path", "headers", "body"}``.
    """

    def __init__(self) -> None:
        self.script: list[Scripted] = []
        self.requests: list[dict[str, Any]] = []
        self.unscripted = 0
        self.responder: Callable[[Any], str] | None = None
        """Answers (content from the request body) once the script is used up."""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler_class())
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )

    # --------------------------------------------------------------- lifecycle

    @property
    def port(self) -> int:
        return int(self._httpd.server_address[1])

    @property
    def root_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def base_url(self) -> str:
        return f"{self.root_url}/v1"

    def start(self) -> ScriptedOpenAIServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()  # releases stalled handlers at once
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

    # --------------------------------------------------------------- scripting

    def reply(self, content: str, usage: tuple[int, int] = (11, 7)) -> None:
        """A normal assistant reply."""
        self.script.append(Scripted(content=content, usage=usage))

    def status(self, code: int, body: Any = None, headers: dict[str, str] | None = None) -> None:
        """An HTTP error (or any status) with a JSON body and headers."""
        payload = body if body is not None else {"error": {"message": f"scripted {code}"}}
        raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        self.script.append(Scripted(status=code, body=raw, headers=dict(headers or {})))

    def malformed(self, body: bytes = b'{"choices": [ this is not json', status: int = 200) -> None:
        """A body that does not parse, served as JSON."""
        self.script.append(Scripted(status=status, body=body))

    def stall(self, seconds: float, then: str = "too late") -> None:
        """Wait ``seconds`` before answering (longer than the client's timeout)."""
        self.script.append(Scripted(content=then, stall_s=seconds))

    @property
    def bodies(self) -> list[dict[str, Any]]:
        return [r["body"] for r in self.requests]

    def _next(self, path: str, headers: dict[str, str], body: Any) -> Scripted | None:
        with self._lock:
            self.requests.append({"path": path, "headers": headers, "body": body})
            if not self.script:
                if self.responder is not None:
                    return Scripted(content=self.responder(body))
                self.unscripted += 1
                return None
            return self.script.pop(0)

    # --------------------------------------------------------------- handler

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                pass  # keep test output quiet

            def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
                length = int(self.headers.get("content-length") or 0)
                raw = self.rfile.read(length)
                try:
                    body: Any = json.loads(raw or b"null")
                except ValueError:
                    body = raw.decode("utf-8", "replace")
                headers = {k.lower(): v for k, v in self.headers.items()}
                path = self.path.split("?")[0]
                if path not in CHAT_PATHS + MESSAGES_PATHS:
                    self._send(404, json.dumps({"error": {"message": "no such path"}}).encode())
                    return
                item = server._next(path, headers, body)
                if item is None:
                    self._send(500, b'{"error": {"message": "no scripted reply left"}}')
                    return
                if item.stall_s and server._stop.wait(item.stall_s):
                    return
                self._answer(item, path, body)

            def _answer(self, item: Scripted, path: str, body: Any) -> None:
                if item.content is None:
                    self._send(item.status, item.body, item.headers)
                    return
                model = body.get("model", "test-model") if isinstance(body, dict) else "?"
                wrap = anthropic_message if path in MESSAGES_PATHS else chat_completion
                payload = wrap(item.content, model, item.usage)
                self._send(200, json.dumps(payload).encode(), item.headers)

            def _send(self, status: int, data: bytes, headers: dict[str, str] | None = None):
                try:
                    self.send_response(status)
                    self.send_header("content-type", "application/json")
                    self.send_header("content-length", str(len(data)))
                    for name, value in (headers or {}).items():
                        self.send_header(name, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a stall past its timeout)

        return Handler
