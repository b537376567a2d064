"""Post-passes over a regressed plan: drop steps that change nothing, fill gathers to the cap.

Operators are monotone (more stock before a step never means less after it,
and never breaks a requirement), so a step whose gains are already held can be
dropped without harming the rest of the plan.

Regression splits a collection lazily (``Get Wood(4) -> Place Table ->
Get Wood(7)``). Since gathering targets are absolute ("until the inventory
holds k"), raising the first target by d makes the later step collect d less,
so totals do not change; the plan just reads ``Get Wood(9) -> Place Table ->
Get Wood(7)``, and a later gather that becomes redundant is dropped.
Every candidate is re-run forward and kept only if it stays valid.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from scalar.planner.operators import Operator, State, choose_n, operator
from scalar.skills.schema import SkillSpec


def run_forward(
    ops: Sequence[Operator], initial: Mapping[str, int], cap: Callable
) -> list[State] | None:
    """States before each op and after the last, or None if some op cannot run."""
    state = dict(initial)
    states = [dict(state)]
    for op in ops:
        if any(state.get(k, 0) < v for k, v in op.requirements.items()):
            return None
        for key, used in op.consumption.items():
            state[key] = state.get(key, 0) - used
        for key, level in op.gain.items():
            state[key] = max(state.get(key, 0), level)
            if (limit := cap(key)) is not None and state[key] > limit:
                return None
        states.append(dict(state))
    return states


def _changes_nothing(op: Operator, state: Mapping[str, int]) -> bool:
    return all(state.get(k, 0) >= v for k, v in op.gain.items())


def prune_redundant(
    ops: Sequence[Operator], initial: Mapping[str, int], cap: Callable, keep_last: bool
) -> list[Operator]:
    """Remove steps whose gains all hold already (the last one stays if ``keep_last``)."""
    current = list(ops)
    changed = True
    while changed:
        changed = False
        states = run_forward(current, initial, cap)
        if states is None:
            return current
        for i, op in enumerate(current):
            if keep_last and i == len(current) - 1:
                break
            if _changes_nothing(op, states[i]):
                del current[i]
                changed = True
                break
    return current


def _count_redundant(ops: Sequence[Operator], states: Sequence[Mapping[str, int]]) -> int:
    return sum(1 for op, state in zip(ops, states) if _changes_nothing(op, state))


def _gathered_key(op: Operator, specs: Mapping[str, SkillSpec]) -> str | None:
    """The resource a plain counted gathering step collects, else None."""
    spec = specs.get(op.skill)
    if spec is None or op.absorbed:
        return None
    key = spec.primary_gain
    return key if spec.gain[key].expression.a > 0 and key not in spec.consumption else None


def _improve_once(
    ops: list[Operator], specs: Mapping[str, SkillSpec], initial: Mapping[str, int], cap: Callable
) -> list[Operator] | None:
    states = run_forward(ops, initial, cap)
    if states is None:
        return None
    redundant = _count_redundant(ops, states)
    for i, op in enumerate(ops):
        key = _gathered_key(op, specs)
        limit = cap(key) if key else None
        if key is None or limit is None:
            continue
        j = next((t for t in range(i + 1, len(ops)) if ops[t].skill == op.skill), None)
        if j is None:
            continue
        headroom = min(limit - states[t + 1].get(key, 0) for t in range(i, j))
        later = ops[j].gain[key] - states[j].get(key, 0)
        delta = min(headroom, later)
        n = choose_n(specs[op.skill].gain[key].expression, op.gain[key] + delta, limit)
        if delta <= 0 or n is None:
            continue
        raised = operator(specs[op.skill], n)
        candidate = [*ops[:i], raised, *ops[i + 1 :]]
        after = run_forward(candidate, initial, cap)
        if after is None:
            continue
        if after[j].get(key, 0) >= ops[j].gain[key]:
            candidate = [*candidate[:j], *candidate[j + 1 :]]
            after = run_forward(candidate, initial, cap)
            if after is None:
                continue
        if _count_redundant(candidate, after) > redundant:
            continue
        return candidate
    return None


def front_load(
    ops: Sequence[Operator], skills: Sequence[SkillSpec], initial: Mapping[str, int], cap: Callable
) -> list[Operator]:
    """Apply the fill-to-cap rewrite until nothing changes (each pass strictly raises a target)."""
    specs = {s.skill_name: s for s in skills}
    current = list(ops)
    for _ in range(4 * len(current) + 1):
        better = _improve_once(current, specs, initial, cap)
        if better is None:
            break
        current = better
    return current


def restore_late(
    ops: Sequence[Operator], initial: Mapping[str, int], cap: Callable, is_intrinsic: Callable
) -> list[Operator]:
    """Move each step that restores an intrinsic (Eat Cow: food) to just before the
    first later step that requires one of its gains.

    Food, drink and energy run down as steps go by, which the symbolic state does not
    model; a restorer run right before its user hands that step a full stomach (a KB
    that requires one, since failure analysis no longer adds them; see
    ``scalar.analysis.symbolic_analyst``). Each move is re-run forward and kept only if
    the plan stays valid.
    """
    current = list(ops)
    for op in [o for o in current if any(is_intrinsic(k) for k in o.gain)]:
        i = current.index(op)
        users = [
            j for j in range(i + 1, len(current)) if set(op.gain) & set(current[j].requirements)
        ]
        if not users or users[0] == i + 1:
            continue
        candidate = current[:i] + current[i + 1 : users[0]] + [op] + current[users[0] :]
        if run_forward(candidate, initial, cap) is not None:
            current = candidate
    return current
