"""Several updates per jitted call: a scan over the update, metrics stacked on device.

An accelerator finishes a small update faster than the host can dispatch the next
one and copy its metrics back; a scan of updates in one program pays that once per
call. The count is traced (at most ``max_updates``, a static bound), so the host can
stop a call exactly where it needs the state (a checkpoint, a curve point, the end of
the run) without a second compilation: the updates past ``count`` are skipped by a
``lax.cond``, not computed and masked.

The metrics come back stacked, ``(max_updates, ...)`` per leaf, so the host books
every update as before: the records, checkpoints and ``scalar resume`` keep the
granularity the user asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

Update = Callable[[Any], tuple[Any, dict]]
"""A pure update: state -> (state, metrics)."""


def auto_updates_per_call(requested: int) -> int:
    """``requested`` if > 0, else 1 on the CPU (an update there takes seconds, so the
    dispatch is noise and a scan only delays the live view) and 8 on an accelerator."""
    if requested > 0:
        return requested
    return 1 if jax.default_backend() == "cpu" else 8


def scan_updates(update: Update, max_updates: int, shapes: Callable[[Any], Any]):
    """``many(state, count) -> (state, metrics (max_updates, ...))``.

    ``update`` is the pure (unjitted) update; ``shapes(state)`` gives its metrics'
    shapes (``jax.eval_shape``) without counting as a trace. Rows of the metrics past
    ``count`` are zeros.
    """
    if max_updates < 1:
        raise ValueError(f"updates per call must be >= 1, got {max_updates}")

    def many(state, count):
        zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes(state))

        def body(carry, i):
            return jax.lax.cond(i < count, update, lambda s: (s, zeros), carry)

        return jax.lax.scan(body, state, jnp.arange(max_updates))

    return many


class MultiUpdate:
    """Mixin for a learner with a pure ``_update`` and a ``trace_count``: jitted scans
    of ``k`` updates per call (``updates(k)``; ``seeds=True``: over stacked seeds)."""

    def _metric_shapes(self, state):
        traces = self.trace_count
        _, shapes = jax.eval_shape(self._update, state)
        self.trace_count = traces  # a shape query, not a compilation
        return shapes

    def updates(self, k: int, seeds: bool = False):
        """The jitted ``many(state, count)`` for ``k`` updates per call (built once)."""
        cache = self.__dict__.setdefault("_many", {})
        if (k, seeds) not in cache:
            many = scan_updates(self._update, k, self._metric_shapes)
            if seeds:
                many = jax.vmap(many, in_axes=(0, None))
            call = jax.jit(many, donate_argnums=0)
            if not seeds and getattr(self, "mesh", None) is not None:
                jitted = call

                def call(state, count):  # placed by ``place``: restore what the host replaced
                    return jitted(jax.device_put(state, self.state_layout(state)), count)

            cache[(k, seeds)] = call
        return cache[(k, seeds)]
