"""A deterministic provider for tests and examples: replies from a script, makes no calls."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from scalar.llm.base import Completion, Request, Usage

Reply = str | Exception | Callable[[Request], str]


@dataclass
class ScriptedProvider:
    """Answers each request with the next scripted reply.

    A reply is text, an exception to raise (e.g. ``TransientError``), or a function of
    the request. Every request is kept in ``requests`` so tests can read the prompts.
    """

    replies: list[Reply] = field(default_factory=list)
    name: str = "scripted"
    model: str = "scripted-model"
    requests: list[Request] = field(default_factory=list)

    def extend(self, replies: Iterable[Reply]) -> None:
        self.replies.extend(replies)

    def complete(self, request: Request) -> Completion:
        self.requests.append(request)
        if not self.replies:
            raise AssertionError("ScriptedProvider: no scripted reply left for this request")
        reply = self.replies.pop(0)
        if isinstance(reply, Exception):
            raise reply
        text = reply(request) if callable(reply) else reply
        words = sum(len(m.content.split()) for m in request.messages)
        return Completion(text=text, usage=Usage(words, len(text.split())), model=self.model)
