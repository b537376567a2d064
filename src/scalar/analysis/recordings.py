"""Cut recorded rollouts (:class:`scalar.algos.scalar.record.Trace`, as numpy) into executions.

An execution of plan step i starts on the first step where step i acts (after a
step of another plan step, or at the start of an episode) and ends on the step
where its termination holds (success) or the episode ends (death or timeout).
A recording starts every env on a new episode (:meth:`ChainEnv.restart`), so the
first step of a trace begins an execution.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from functools import cache

import numpy as np

from scalar.analysis.trajectory import COUNTED_KINDS, Change, Execution
from scalar.symbolic.endings import failure_cause, ran_out_order
from scalar.symbolic.registry import FactorRegistry


@cache
def action_names(env_name: str) -> tuple[str, ...]:
    """Action names of the game, by action index."""
    if env_name == "classic":
        from craftax.craftax_classic.constants import Action
    else:
        from craftax.craftax.constants import Action
    return tuple(a.name for a in sorted(Action, key=lambda a: a.value))


def concat(traces: Sequence) -> dict[str, np.ndarray]:
    """Host copies of several consecutive recordings, joined along time."""
    fields = traces[0]._fields
    host = [{f: np.asarray(getattr(t, f)) for f in fields} for t in traces]
    return {f: np.concatenate([h[f] for h in host], axis=0) for f in fields}


def extract(
    trace: dict[str, np.ndarray],
    registry: FactorRegistry,
    steps: Sequence[tuple[str, int]],
    want: set[int] | None = None,
    limit: int | None = None,
    unfinished_after: int | None = None,
    first_per_env: bool = False,
) -> dict[int, list[Execution]]:
    """Executions per plan-step index (``steps[i] = (skill, n)``), env by env.

    ``want`` restricts to some plan steps; ``limit`` caps the successes kept per step
    (the first ones, as the paper's first K successful executions); failures are kept
    up to the same cap. With ``unfinished_after``, an execution still running when the
    recording ends, after at least that many steps, is kept as an ``unfinished`` failure
    (Craftax episodes outlast any recording, so timeouts are rarely seen whole).

    ``first_per_env``: only each env's first execution of a step is kept, and failures
    are not capped: a sample of how executions end. The first K failures to end are the
    quickest deaths: Eat Plant's reviews read death by damage (9 of 10, within a round)
    where its agents, rolled out from fresh worlds, mostly died with no energy left.
    """
    counted = [f for f in registry.factors if f.kind in COUNTED_KINDS]
    closest = [f for f in registry.factors if f.kind == "closest"]
    names = action_names(registry.env_name)
    pointer, done, finished = trace["pointer"], trace["done"], trace["finished"]
    horizon, num_envs = pointer.shape
    out: dict[int, list[Execution]] = {i: [] for i in range(len(steps))}
    kept: Counter = Counter()
    for env in range(num_envs):
        start, seen = None, set()
        for t in range(horizon):
            p = int(pointer[t, env])
            begins = t == 0 or done[t - 1, env] or pointer[t - 1, env] != p
            if begins:
                start = t
            if start is None:
                continue
            if finished[t, env] or done[t, env]:
                success = bool(finished[t, env])
                first = p not in seen
                seen.add(p)
                if (want is None or p in want) and p < len(steps) and (first or not first_per_env):
                    key = (p, success)
                    uncapped = first_per_env and not success
                    if limit is None or uncapped or kept[key] < limit:
                        kept[key] += 1
                        out[p].append(
                            _execution(
                                trace,
                                env,
                                start,
                                t,
                                success,
                                steps[p],
                                counted,
                                closest,
                                names,
                                registry,
                            )
                        )
                start = None
        p = int(pointer[-1, env])
        long_enough = unfinished_after is not None and start is not None
        wanted = p < len(steps) and (want is None or p in want)
        wanted = wanted and not (first_per_env and p in seen)
        room = limit is None or first_per_env or kept[(p, False)] < limit
        if long_enough and horizon - start >= unfinished_after and wanted and room:
            kept[(p, False)] += 1
            out[p].append(
                _execution(
                    trace,
                    env,
                    start,
                    horizon - 1,
                    False,
                    steps[p],
                    counted,
                    closest,
                    names,
                    registry,
                    unfinished=True,
                )
            )
    return out


def _execution(
    trace,
    env,
    start,
    end,
    success,
    step,
    counted,
    closest,
    names,
    registry,
    unfinished: bool = False,
) -> Execution:
    z, z_next, action = trace["z"], trace["z_next"], trace["action"]
    idx = np.asarray([f.index for f in counted])
    rows = slice(start, end + 1)
    before, after = z[rows, env][:, idx], z_next[rows, env][:, idx]
    changes = []
    for t, row in enumerate(after - before):
        nonzero = np.flatnonzero(row)
        if nonzero.size:
            deltas = {counted[i].name: float(row[i]) for i in nonzero}
            changes.append(Change(t, names[int(action[start + t, env])], deltas))
    z_start = {f.name: float(v) for f, v in zip(counted, before[0])}
    z_end = {f.name: float(v) for f, v in zip(counted, after[-1])}
    counts = Counter(names[int(a)] for a in action[rows, env])
    cidx = np.asarray([f.index for f in closest], dtype=int)
    nearest = {}
    if cidx.size:
        lows = np.minimum(z[rows, env][:, cidx].min(0), z_next[rows, env][:, cidx].min(0))
        nearest = {f.name: float(v) for f, v in zip(closest, lows)}
    outcome, cause = "success", None
    if unfinished:
        outcome = "unfinished"
    elif not success:
        z_all = np.concatenate([z[rows, env][:1], z_next[rows, env]])
        outcome, cause = failure_cause(z_end, nearest, ran_out_order(z_all, registry))
    return Execution(
        skill=step[0],
        n=int(step[1]),
        outcome=outcome,
        z_start=z_start,
        z_end=z_end,
        changes=tuple(changes),
        action_counts=dict(counts),
        length=end - start + 1,
        restored=bool(trace["restored"][start, env]),
        death_cause=cause,
        nearest=nearest,
    )
