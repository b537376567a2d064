"""The KB's skill graph as inline SVG for ``scalar report``: one box per skill laid out
by dependency layer, an edge from A to B where B requires something A gains, and the
goal plan's skills highlighted (folded ephemeral skills too)."""

from __future__ import annotations

from typing import NamedTuple

from scalar.experiments.report_io import esc


class Node(NamedTuple):
    name: str
    layer: int
    x: float
    y: float


def skill_edges(skills: list[dict]) -> list[tuple[str, str, list[str]]]:
    """(A, B, keys): B requires the keys A gains."""
    gains = {s["skill_name"]: set(s.get("gain") or {}) for s in skills}
    edges = []
    for b in skills:
        needs = set(b.get("requirements") or {})
        for a, gained in gains.items():
            if a != b["skill_name"] and gained & needs:
                edges.append((a, b["skill_name"], sorted(gained & needs)))
    return edges


def layout(skills: list[dict], edges, width=190, height=70) -> dict[str, Node]:
    """Layer = the longest chain of providers below a skill (cycles capped); within a
    layer, skills sit near the mean position of their providers."""
    names = [s["skill_name"] for s in skills]
    layer = dict.fromkeys(names, 0)
    for _ in range(len(names)):
        for a, b, _shared in edges:
            layer[b] = min(len(names), max(layer[b], layer[a] + 1))
    nodes: dict[str, Node] = {}
    for depth in sorted(set(layer.values())):
        row = [n for n in names if layer[n] == depth]
        providers = {n: [nodes[a].x for a, b, _ in edges if b == n and a in nodes] for n in row}
        row.sort(key=lambda n: sum(providers[n]) / len(providers[n]) if providers[n] else -1)
        for i, n in enumerate(row):
            nodes[n] = Node(n, depth, 10 + i * width, 10 + depth * height)
    return nodes


def skill_graph_svg(skills: list[dict], plan_steps: list) -> str:
    """Inline SVG: one box per skill by dependency layer, an arrow A -> B where B needs
    what A gains; the goal plan's skills are highlighted with their order and count."""
    w, h = 172, 34
    edges = skill_edges(skills)
    nodes = layout(skills, edges)
    order = {}  # skill -> its label on the plan; folded ephemeral skills as "k+"
    for i, step in enumerate(plan_steps, 1):
        order |= {name: f"{i}+ {name} ×{n}" for name, n in step.absorbed}
        order[step.skill] = f"{i}. {step.skill} ×{step.n}"
    width = max(n.x for n in nodes.values()) + w + 10
    height = max(n.y for n in nodes.values()) + h + 10
    out = [
        f'<svg class="graph" viewBox="0 0 {width:.0f} {height:.0f}" width="{width:.0f}" role="img">',
        '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="6" '
        'markerHeight="6" orient="auto"><path d="M0,0 L10,5 L0,10 z" fill="#666"/></marker></defs>',
    ]
    for a, b, keys in edges:
        na, nb = nodes[a], nodes[b]
        x1, y1, x2, y2 = na.x + w / 2, na.y + h, nb.x + w / 2, nb.y
        if nb.y <= na.y:  # a cycle or same layer: go around the side
            x1, y1, x2, y2 = na.x + w, na.y + h / 2, nb.x, nb.y + h / 2
        on_plan = a in order and b in order
        style = "stroke:#b45f06;stroke-width:2" if on_plan else "stroke:#999;stroke-width:1"
        mid = (y1 + y2) / 2
        out.append(
            f'<path d="M{x1:.0f},{y1:.0f} C{x1:.0f},{mid:.0f} {x2:.0f},{mid:.0f} {x2:.0f},{y2:.0f}" '
            f'style="fill:none;{style}" marker-end="url(#arrow)"><title>{esc(a)} → {esc(b)}: '
            f"{esc(', '.join(keys))}</title></path>"
        )
    for node in nodes.values():
        on_plan = node.name in order
        fill, stroke = ("#ffd966", "#b45f06") if on_plan else ("#eef2f7", "#8899aa")
        label = order.get(node.name, node.name)
        label = label if len(label) <= 26 else label[:25] + "…"
        out.append(
            f'<g><title>{esc(node.name)}</title><rect x="{node.x:.0f}" y="{node.y:.0f}" width="{w}" '
            f'height="{h}" rx="6" style="fill:{fill};stroke:{stroke}"/>'
            f'<text x="{node.x + w / 2:.0f}" y="{node.y + h / 2 + 4:.0f}" text-anchor="middle">'
            f"{esc(label)}</text></g>"
        )
    return "\n".join([*out, "</svg>"])
