"""How much of the machine a timing had: CPU the host stole, and CPU other processes used.

Benchmark ratios are measured in one sitting, and on a shared or virtual machine they
only compare like with like when nothing else took the CPU meanwhile. A load average
cannot tell: a hypervisor that gives the cores to another tenant (``steal``) leaves
the load unchanged and every round slower. ``/proc/stat`` (Linux) counts the
machine's busy, idle and stolen ticks; this process's own CPU time, its children's
included (the reference harness runs each side as a subprocess), comes from
``os.times``. Where ``/proc/stat`` cannot be read the meter measures nothing.

No JAX here: the benchmarks import it before anything is compiled.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

STAT_PATH = Path("/proc/stat")

BUSY_WARNING = 0.05
"""A round in which the host stole, or other processes used, more than this share of
the machine's CPU time is flagged: its timings are not like the others'."""

# /proc/stat's aggregate "cpu" line: user nice system idle iowait irq softirq steal
# (guest and guest_nice follow, already counted in user and nice).
_FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
_BUSY = ("user", "nice", "system", "irq", "softirq")


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@dataclass(frozen=True)
class CpuShare:
    """Shares of the machine's CPU time over one measured span (0..1 each)."""

    wall_s: float
    steal: float
    """Taken by the host for other guests."""
    others: float
    """Busy in processes other than this one and its children."""

    @property
    def disturbed(self) -> bool:
        return max(self.steal, self.others) > BUSY_WARNING

    def to_dict(self) -> dict:
        return {"wall_s": self.wall_s, "steal": self.steal, "others": self.others}


@dataclass(frozen=True)
class _Mark:
    ticks: dict[str, int]
    own_cpu_s: float
    wall: float


class CpuMeter:
    """``mark = meter.start()`` ... ``meter.stop(mark)`` gives the span's CpuShare, or
    None where the counters cannot be read (not Linux, or an unreadable file)."""

    def __init__(
        self,
        stat_path: Path = STAT_PATH,
        own_cpu_s: Callable[[], float] = _own_cpu_s,
        clock: Callable[[], float] = time.perf_counter,
    ):
        self.stat_path = Path(stat_path)
        self.own_cpu_s = own_cpu_s
        self.clock = clock
        try:
            self.ticks_per_s = float(os.sysconf("SC_CLK_TCK"))
        except (AttributeError, ValueError, OSError):
            self.ticks_per_s = 100.0

    def _ticks(self) -> dict[str, int] | None:
        try:
            with self.stat_path.open() as f:
                line = f.readline(4096)
        except (OSError, UnicodeDecodeError):
            return None
        parts = line.split()
        if len(parts) < 1 + len(_FIELDS) or parts[0] != "cpu":
            return None
        try:
            return {name: int(v) for name, v in zip(_FIELDS, parts[1:], strict=False)}
        except ValueError:
            return None

    def start(self) -> _Mark | None:
        ticks = self._ticks()
        return None if ticks is None else _Mark(ticks, self.own_cpu_s(), self.clock())

    def stop(self, mark: _Mark | None) -> CpuShare | None:
        if mark is None:
            return None
        ticks = self._ticks()
        if ticks is None:
            return None
        delta = {k: ticks[k] - mark.ticks[k] for k in _FIELDS}
        total = sum(delta.values())
        if total <= 0 or any(v < 0 for v in delta.values()):
            return None
        busy_s = sum(delta[k] for k in _BUSY) / self.ticks_per_s
        own_s = self.own_cpu_s() - mark.own_cpu_s
        others = max(busy_s - own_s, 0.0) * self.ticks_per_s / total
        return CpuShare(
            wall_s=self.clock() - mark.wall,
            steal=delta["steal"] / total,
            others=min(others, 1.0),
        )


def disturbed_note(shares: Sequence[CpuShare | None], what: str = "round") -> str | None:
    """One line naming the spans (1-based) that were disturbed, or None if none were."""
    bad = [(i + 1, s) for i, s in enumerate(shares) if s is not None and s.disturbed]
    if not bad:
        return None
    worst_steal = max(s.steal for _, s in bad)
    worst_others = max(s.others for _, s in bad)
    causes = [
        text
        for share, text in (
            (worst_steal, f"up to {worst_steal:.0%} stolen by the host"),
            (worst_others, f"up to {worst_others:.0%} used by other processes"),
        )
        if share > BUSY_WARNING
    ]
    spans = ", ".join(str(i) for i, _ in bad)
    verdict = (
        "no timing here is from a quiet machine"
        if len(bad) == len(shares)
        else f"timings from {'them' if len(bad) > 1 else 'it'} do not compare with the rest"
    )
    return f"CPU not quiet in {what} {spans} of {len(shares)}: {' and '.join(causes)}; {verdict}"


def summarize(shares: Sequence[CpuShare | None]) -> dict | None:
    """JSON for a list of spans: each span's shares, and which were disturbed."""
    if all(s is None for s in shares):
        return None
    return {
        "spans": [None if s is None else s.to_dict() for s in shares],
        "disturbed": [i + 1 for i, s in enumerate(shares) if s is not None and s.disturbed],
        "threshold": BUSY_WARNING,
    }
