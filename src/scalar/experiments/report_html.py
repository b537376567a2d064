"""HTML pieces of ``scalar report``: escaped tables, notes, inlined images, table.md."""

from __future__ import annotations

import base64
import json
from typing import Any

from scalar.experiments.report_io import esc


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


def pre_json(data: Any) -> str:
    return f"<pre>{esc(json.dumps(data, indent=2, default=str))}</pre>"


def table(header: list[str], rows: list[list[Any]]) -> str:
    """An HTML table, every cell escaped."""
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def markdown_html(text: str) -> str:
    """table.md as HTML: pipe tables as tables, ``#`` lines as headings, the rest as
    paragraphs (all that table.md holds)."""
    out, block = [], []

    def flush() -> None:
        rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in block]
        rows = [r for r in rows if not all(c and set(c) <= set("-: ") for c in r)]
        if rows:
            width = max(len(r) for r in rows)
            out.append(table(rows[0], [r + [""] * (width - len(r)) for r in rows[1:]]))
        block.clear()

    for line in text.splitlines():
        if line.strip().startswith("|"):
            block.append(line)
            continue
        flush()
        if line.startswith("#"):
            out.append(f"<h3>{esc(line.lstrip('#').strip())}</h3>")
        elif line.strip():
            out.append(f"<p>{esc(line.strip())}</p>")
    flush()
    return "\n".join(out)


def data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def img(data: bytes, mime: str, alt: str, css: str = "") -> str:
    style = f' class="{css}"' if css else ""
    return f'<img{style} alt="{esc(alt)}" src="{data_uri(data, mime)}">'


def pct(rate: Any) -> str:
    return "—" if not isinstance(rate, int | float) else f"{100 * rate:.1f}"
