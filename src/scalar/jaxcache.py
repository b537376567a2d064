"""JAX's persistent compilation cache, shared by the CLI, tests and benchmarks.

``SCALAR_COMPILE_REPORT=DIR`` also records, in every process that enables the cache
(the test workers and the CLI processes tests start), how long JAX spent tracing,
lowering and compiling each program and whether the persistent cache answered, and
writes it at a normal exit (a killed process writes nothing) to
``DIR/compile-<pid>.jsonl``, one line per event, labelled with ``label`` (the running
test's id under pytest, the command line otherwise).
``python -m scalar.jaxcache DIR`` sums such a directory: where a cold suite's
compilation time goes.
"""

from __future__ import annotations

import atexit
import functools
import json
import os
import sys
from collections import defaultdict
from pathlib import Path

label = " ".join([Path(sys.argv[0]).name, *sys.argv[1:3]])
"""What the compile report files the next events under (a test id, set by the tests)."""

_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/compilation_cache/compile_time_saved_sec": "saved",
}


def cache_dir() -> Path:
    return Path(os.environ.get("SCALAR_JAX_CACHE", Path.home() / ".cache" / "scalar" / "jax"))


def min_compile_secs() -> float:
    """Programs that compile faster than this are not written to the cache:
    ``SCALAR_JAX_CACHE_MIN_SECS``, 1 s unless set (the tests set 0, see tests/conftest.py)."""
    raw = os.environ.get("SCALAR_JAX_CACHE_MIN_SECS", "1.0")
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(
            f"SCALAR_JAX_CACHE_MIN_SECS must be a number of seconds, got {raw!r}"
        ) from None
    if not value >= 0:
        raise ValueError(f"SCALAR_JAX_CACHE_MIN_SECS must be >= 0, got {raw!r}")
    return value


def enable() -> Path | None:
    """Turn the cache on (idempotent); ``SCALAR_JAX_CACHE=off`` disables it."""
    report = os.environ.get("SCALAR_COMPILE_REPORT")
    if report:
        _report_to(Path(report))
    if os.environ.get("SCALAR_JAX_CACHE") == "off":
        return None
    import jax

    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_secs())
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


@functools.cache  # one listener a process, however often the cache is turned on
def _report_to(directory: Path) -> None:
    from jax import monitoring

    events: list[tuple[str, str, str, float]] = []

    def on_duration(event: str, duration: float, fun_name: str = "", **_: object) -> None:
        kind = _EVENTS.get(event)
        if kind is not None:
            events.append((label, kind, fun_name, round(duration, 4)))

    def write() -> None:
        directory.mkdir(parents=True, exist_ok=True)
        lines = (json.dumps(dict(zip(("label", "kind", "fun", "secs"), e))) for e in events)
        (directory / f"compile-{os.getpid()}.jsonl").write_text("".join(x + "\n" for x in lines))

    monitoring.register_event_duration_secs_listener(on_duration)
    atexit.register(write)


def summarise(directory: Path, top: int = 40) -> str:
    """Seconds of tracing, lowering and compiling per label and per program, largest first."""
    by_label: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    by_fun: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    totals: dict[str, float] = defaultdict(float)
    for path in sorted(directory.glob("compile-*.jsonl")):
        for line in path.read_text().splitlines():
            e = json.loads(line)
            for table, key in ((by_label, e["label"]), (by_fun, e["fun"])):
                table[key][e["kind"]] += e["secs"]
                table[key]["n_" + e["kind"]] += 1
            totals[e["kind"]] += e["secs"]
    out = ["total " + ", ".join(f"{k} {v:.0f} s" for k, v in sorted(totals.items()))]
    for name, table in (("label", by_label), ("program", by_fun)):
        out.append(f"\nby {name} (compile s, n; trace s; lower s):")
        rows = sorted(table.items(), key=lambda kv: -kv[1]["compile"])[:top]
        for key, t in rows:
            out.append(
                f"{t['compile']:8.1f} {int(t['n_compile']):4d}  {t['trace']:6.1f}  "
                f"{t['lower']:6.1f}  {key}"
            )
    return "\n".join(out)


if __name__ == "__main__":
    print(summarise(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 40))
