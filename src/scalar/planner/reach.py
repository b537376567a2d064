"""Forward reachability in BFS layers, producer choice, and why a fact is unreachable.

Round 0 is the initial state. In round r every skill whose requirements (at
n = 1) hold in the facts of round r - 1 becomes runnable (its *layer* is r),
and its gains raise the reachable level of each gain key. This is the
breadth-first traversal of Appendix D.2: a skill's prerequisites always sit
in earlier layers. It always terminates (each round adds a skill), so cyclic
KBs cannot hang the planner; their facts are simply never reached, and
:func:`explain` says which cycle or missing factor is to blame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from scalar.planner.operators import cap_of, max_gain
from scalar.skills.schema import SkillSpec
from scalar.symbolic.registry import FactorRegistry


@dataclass(frozen=True)
class Reachability:
    """Which skills can ever run, and when each fact level first becomes reachable."""

    skills: tuple[SkillSpec, ...]
    registry: FactorRegistry
    initial: Mapping[str, int]
    skill_layer: Mapping[str, int]
    """Runnable skills -> BFS layer (1-based)."""
    history: Mapping[str, tuple[tuple[int, int], ...]]
    """key -> increasing ((layer, level), ...): the level reachable from that layer on."""

    def level(self, key: str) -> int:
        """Highest level of ``key`` any composition of skills can reach."""
        steps = self.history.get(key)
        return steps[-1][1] if steps else 0

    def layer(self, key: str, level: int) -> int | None:
        """First layer at which ``key >= level`` is reachable (0 = initially true)."""
        for layer, reached in self.history.get(key, ()):
            if reached >= level:
                return layer
        return None

    def producers(self, key: str, level: int) -> list[SkillSpec]:
        """Runnable skills able to raise ``key`` to ``level``, best first (lowest layer, KB order)."""
        cap = cap_of(self.registry, key)
        able = [
            (self.skill_layer[s.skill_name], i, s)
            for i, s in enumerate(self.skills)
            if s.skill_name in self.skill_layer
            and key in s.gain
            and (best := max_gain(s.gain[key].expression, cap)) is not None
            and best >= level
        ]
        return [s for _, _, s in sorted(able, key=lambda t: (t[0], t[1]))]


def _runnable(spec: SkillSpec, levels: Mapping[str, int]) -> bool:
    return all(levels.get(k, 0) >= e.ceil(1) for k, e in spec.requirements.items())


def reachability(
    skills: Sequence[SkillSpec], registry: FactorRegistry, initial: Mapping[str, int]
) -> Reachability:
    """BFS over skills from ``initial``; see the module docstring."""
    levels = dict(initial)
    history: dict[str, list[tuple[int, int]]] = {k: [(0, v)] for k, v in initial.items() if v > 0}
    skill_layer: dict[str, int] = {}
    layer = 0
    while True:
        layer += 1
        fresh = [s for s in skills if s.skill_name not in skill_layer and _runnable(s, levels)]
        if not fresh:
            break
        raised: dict[str, int] = {}
        for spec in fresh:
            skill_layer[spec.skill_name] = layer
            for key, gain in spec.gain.items():
                best = max_gain(gain.expression, cap_of(registry, key))
                if best is not None and best > max(levels.get(key, 0), raised.get(key, 0)):
                    raised[key] = best
        for key, best in raised.items():
            levels[key] = best
            history.setdefault(key, []).append((layer, best))
    frozen = {k: tuple(v) for k, v in history.items()}
    return Reachability(tuple(skills), registry, dict(initial), skill_layer, frozen)


@dataclass(frozen=True)
class Blocker:
    """Why one fact is unreachable."""

    message: str
    missing: tuple[str, ...] = ()
    """Factors that no skill can raise far enough (leaves of the explanation)."""
    cycle: tuple[str, ...] = ()
    """Skills that need each other's gains, in order, when a cycle is to blame."""


def _unmet(reach: Reachability, spec: SkillSpec) -> list[tuple[str, int]]:
    return [(k, e.ceil(1)) for k, e in spec.requirements.items() if reach.level(k) < e.ceil(1)]


def _able(reach: Reachability, key: str, level: int) -> list[SkillSpec]:
    cap = cap_of(reach.registry, key)
    return [
        s
        for s in reach.skills
        if key in s.gain
        and (best := max_gain(s.gain[key].expression, cap)) is not None
        and best >= level
    ]


def explain(reach: Reachability, key: str, level: int) -> Blocker:
    """Why ``key >= level`` cannot be reached: a cycle, or the missing factors and the chain to them."""
    cycle = _find_cycle(reach, key, level)
    if cycle:
        return Blocker(cycle_message(reach, cycle), cycle=tuple(cycle))
    leaves, parent = _missing_leaves(reach, key, level)
    if not leaves:  # cannot happen for a truly unreachable fact; keep the message honest anyway
        return Blocker(f"{key} >= {level} is not reachable from the initial state")
    first = leaves[0]
    message = _leaf_message(reach, *first)
    chain = _chain(parent, first)
    if chain:
        message += f" (needed because {chain})"
    if len(leaves) > 1:
        message += "; also missing: " + ", ".join(f"{k} >= {v}" for k, v in leaves[1:])
    return Blocker(message, missing=tuple(dict.fromkeys(k for k, _ in leaves)))


def _leaf_message(reach: Reachability, key: str, level: int) -> str:
    gainers = [s.skill_name for s in reach.skills if key in s.gain]
    if not gainers:
        return f"no skill gains {key!r}"
    cap = cap_of(reach.registry, key)
    return f"no skill can raise {key!r} to {level} (cap {cap}); gained by {', '.join(map(repr, gainers))}"


Fact = tuple[str, int]


def _missing_leaves(
    reach: Reachability, key: str, level: int
) -> tuple[list[Fact], dict[Fact, tuple[Fact, str]]]:
    """Unreachable facts with no able producer at all (breadth-first from ``key``), and parents."""
    leaves: list[Fact] = []
    parent: dict[Fact, tuple[Fact, str]] = {}
    seen = {(key, level)}
    queue = [(key, level)]
    while queue:
        fact = queue.pop(0)
        able = _able(reach, *fact)
        if not able:
            leaves.append(fact)
        for spec in able:
            for nxt in _unmet(reach, spec):
                if nxt not in seen:
                    seen.add(nxt)
                    parent[nxt] = (fact, spec.skill_name)
                    queue.append(nxt)
    return leaves, parent


def _chain(parent: dict[Fact, tuple[Fact, str]], leaf: Fact) -> str:
    links = []
    fact = leaf
    while fact in parent:
        above, via = parent[fact]
        links.append(f"{via!r} needs {fact[0]} >= {fact[1]}")
        fact = above
    return ", ".join(reversed(links))


def _find_cycle(reach: Reachability, key: str, level: int) -> list[str]:
    """A cycle of blocked skills below ``key >= level``, or [] (iterative DFS, no recursion)."""
    roots = [
        s.skill_name for s in _able(reach, key, level) if s.skill_name not in reach.skill_layer
    ]
    graph = blocked_graph(reach)
    state: dict[str, int] = {}  # 1 on the DFS path, 2 finished
    for root in roots:
        path: list[str] = []
        stack: list[tuple[str, int]] = [(root, 0)]
        while stack:
            node, i = stack.pop()
            if i == 0:
                if state.get(node) == 2:
                    continue
                state[node] = 1
                path.append(node)
            edges = graph.get(node, [])
            if i < len(edges):
                stack.append((node, i + 1))
                nxt = edges[i][1]
                if state.get(nxt) == 1:
                    return path[path.index(nxt) :]
                if state.get(nxt) != 2:
                    stack.append((nxt, 0))
            else:
                state[node] = 2
                path.pop()
    return []


def blocked_graph(reach: Reachability) -> dict[str, list[tuple[str, str]]]:
    """Unrunnable skill -> [(unmet fact, unrunnable skill that could provide it)]."""
    graph: dict[str, list[tuple[str, str]]] = {}
    for spec in reach.skills:
        if spec.skill_name in reach.skill_layer:
            continue
        edges = []
        for key, level in _unmet(reach, spec):
            for producer in _able(reach, key, level):
                edges.append((f"{key} >= {level}", producer.skill_name))
        graph[spec.skill_name] = edges
    return graph


def cycle_message(reach: Reachability, cycle: list[str]) -> str:
    """``cycle: 'A' needs x >= 1, which only 'B' could give; 'B' needs ...``."""
    graph = blocked_graph(reach)
    links = []
    for i, name in enumerate(cycle):
        nxt = cycle[(i + 1) % len(cycle)]
        fact = next(f for f, p in graph[name] if p == nxt)
        links.append(f"{name!r} needs {fact}, which only {nxt!r} could give")
    return "cycle: " + "; ".join(links)


def blocked_cycles(reach: Reachability) -> list[list[str]]:
    """Every cycle among unrunnable skills (strongly connected components), for reports."""
    graph = {k: [p for _, p in v] for k, v in blocked_graph(reach).items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(node: str) -> None:  # KBs hold tens of skills; recursion depth is fine
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, []):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1 or node in graph.get(node, []):
                out.append(list(reversed(component)))

    for node in graph:
        if node not in index:
            visit(node)
    return out
