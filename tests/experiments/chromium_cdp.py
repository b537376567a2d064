"""Open a page in headless Chromium and drive it over the DevTools protocol (aiohttp's
websocket client): what the tests of ``report.html`` need from a real browser.

``open_page`` returns what the page showed: its section headings, a full-page
screenshot, screenshots of its first animated image taken some time apart, and every
console error or warning, uncaught exception and failed load the browser logged.
"""

from __future__ import annotations

import asyncio
import base64
import json
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FIND_GIF = """(() => {
  const img = [...document.images].find(i => i.src.startsWith('data:image/gif'));
  const heads = [...document.querySelectorAll('h2')].map(h => h.textContent.trim());
  if (!img) return {heads, gif: null};
  img.scrollIntoView();
  const r = img.getBoundingClientRect();
  return {heads, gif: {x: r.x + scrollX, y: r.y + scrollY, width: r.width, height: r.height},
          complete: img.complete, natural: img.naturalWidth};
})()"""


@dataclass
class PageVisit:
    headings: list[str]
    screenshot: bytes
    gif_frames: list[bytes] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    """Console errors and warnings, uncaught exceptions, failed loads."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _problem(event: dict[str, Any]) -> str | None:
    method, params = event.get("method"), event.get("params", {})
    if method == "Runtime.exceptionThrown":
        return "exception: " + json.dumps(params.get("exceptionDetails", {}))[:300]
    if method == "Runtime.consoleAPICalled" and params.get("type") in (
        "error",
        "warning",
        "assert",
    ):
        return f"console.{params['type']}: " + json.dumps(params.get("args", []))[:300]
    if method == "Log.entryAdded" and params["entry"].get("level") in ("error", "warning"):
        entry = params["entry"]
        return f"log {entry['level']} ({entry.get('source')}): {entry.get('text', '')[:300]}"
    if method == "Network.loadingFailed":
        return "load failed: " + json.dumps(params)[:300]
    return None


async def _visit(chromium: str, page: Path, frames: int, gap_s: float) -> PageVisit:
    import aiohttp

    port = _free_port()
    proc = subprocess.Popen(
        [
            *(chromium, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run"),
            *(f"--remote-debugging-port={port}", "--window-size=1280,1000", "about:blank"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        async with aiohttp.ClientSession() as session:
            deadline = time.monotonic() + 60
            while True:
                try:
                    async with session.get(f"http://127.0.0.1:{port}/json") as reply:
                        tabs = await reply.json()
                    break
                except aiohttp.ClientError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("chromium's DevTools endpoint never came up") from None
                    await asyncio.sleep(0.1)
            url = next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
            async with session.ws_connect(url, max_msg_size=0) as ws:
                events: list[dict] = []
                ids = iter(range(1, 1 << 30))

                async def call(method: str, **params: Any) -> dict:
                    me = next(ids)
                    await ws.send_str(json.dumps({"id": me, "method": method, "params": params}))
                    while True:
                        message = json.loads((await ws.receive(timeout=60)).data)
                        if message.get("id") == me:
                            if "error" in message:
                                raise RuntimeError(f"{method}: {message['error']}")
                            return message.get("result", {})
                        events.append(message)

                for domain in ("Page", "Runtime", "Log", "Network"):
                    await call(f"{domain}.enable")
                await call("Page.navigate", url=page.resolve().as_uri())
                while not any(e.get("method") == "Page.loadEventFired" for e in events):
                    await call("Runtime.evaluate", expression="1")  # collects events
                    await asyncio.sleep(0.05)
                found = (await call("Runtime.evaluate", expression=FIND_GIF, returnByValue=True))[
                    "result"
                ]["value"]
                size = (await call("Page.getLayoutMetrics"))["cssContentSize"]
                whole = {"x": 0, "y": 0, "width": size["width"], "height": size["height"]}
                shot = await call(
                    "Page.captureScreenshot",
                    format="png",
                    captureBeyondViewport=True,
                    clip=whole | {"scale": 1},
                )
                gif_frames = []
                for _ in range(frames if found["gif"] else 0):
                    clip = found["gif"] | {"scale": 1}
                    part = await call("Page.captureScreenshot", format="png", clip=clip)
                    gif_frames.append(base64.b64decode(part["data"]))
                    await asyncio.sleep(gap_s)
                await call("Runtime.evaluate", expression="1")
                problems = [p for p in map(_problem, events) if p]
                return PageVisit(
                    found["heads"], base64.b64decode(shot["data"]), gif_frames, problems
                )
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def open_page(chromium: str, page: Path, frames: int = 4, gap_s: float = 0.6) -> PageVisit:
    return asyncio.run(_visit(chromium, page, frames, gap_s))
