"""The benchmark's CPU meter: stolen and others' shares from /proc/stat-style counters."""

from __future__ import annotations

import pytest

from scalar.experiments.cpu_meter import CpuMeter, CpuShare, disturbed_note, summarize


class FakeMachine:
    """A /proc/stat file and this process's CPU seconds, both advanced by the test."""

    def __init__(self, tmp_path):
        self.path = tmp_path / "stat"
        self.ticks = dict(
            user=1000, nice=0, system=100, idle=5000, iowait=10, irq=0, softirq=5, steal=0
        )
        self.own_s = 0.0
        self.write()

    def write(self, head: str = "cpu "):
        values = " ".join(str(v) for v in self.ticks.values())
        self.path.write_text(f"{head}{values} 0 0\ncpu0 1 2 3 4 5 6 7 8 0 0\n")

    def advance(self, **ticks):
        for k, v in ticks.items():
            self.ticks[k] += v
        self.write()

    def meter(self) -> CpuMeter:
        m = CpuMeter(self.path, own_cpu_s=lambda: self.own_s, clock=lambda: 0.0)
        m.ticks_per_s = 100.0
        return m


def test_quiet_span_is_all_ours(tmp_path):
    fake = FakeMachine(tmp_path)
    meter = fake.meter()
    mark = meter.start()
    fake.advance(user=380, system=20)  # 4 CPU-seconds busy, all of them ours
    fake.own_s += 4.0
    share = meter.stop(mark)
    assert share == CpuShare(wall_s=0.0, steal=0.0, others=0.0)
    assert not share.disturbed


def test_steal_and_other_processes_are_shares_of_the_machine(tmp_path):
    fake = FakeMachine(tmp_path)
    meter = fake.meter()
    mark = meter.start()
    # 10 CPU-seconds in all: 4 ours, 2 someone else's, 1 idle, 3 stolen by the host
    fake.advance(user=550, system=50, idle=100, steal=300)
    fake.own_s += 4.0
    share = meter.stop(mark)
    assert share.steal == pytest.approx(0.3)
    assert share.others == pytest.approx(0.2)
    assert share.disturbed


def test_children_cpu_is_not_counted_as_others(tmp_path):
    """The default clock of own CPU includes children (the reference harness's sides)."""
    fake = FakeMachine(tmp_path)
    meter = fake.meter()
    mark = meter.start()
    fake.advance(user=200)
    fake.own_s += 2.5  # more than the machine counted (tick rounding): never negative
    assert meter.stop(mark).others == 0.0


@pytest.mark.parametrize(
    "content",
    ["", "intr 1 2 3\n", "cpu 1 2 3\n", "cpu a b c d e f g h\n", "\x00\xff" * 10],
)
def test_unreadable_counters_measure_nothing(tmp_path, content):
    fake = FakeMachine(tmp_path)
    meter = fake.meter()
    mark = meter.start()
    fake.path.write_bytes(content.encode("latin-1"))
    assert meter.stop(mark) is None


def test_missing_file_and_counters_going_backwards(tmp_path):
    meter = CpuMeter(tmp_path / "absent")
    assert meter.start() is None and meter.stop(None) is None
    fake = FakeMachine(tmp_path)
    meter = fake.meter()
    mark = meter.start()
    fake.advance(user=-500, idle=600)  # a counter wrapped or the file was swapped
    assert meter.stop(mark) is None


def test_note_names_the_disturbed_rounds_only():
    quiet = CpuShare(1.0, 0.0, 0.01)
    stolen = CpuShare(1.0, 0.38, 0.0)
    busy = CpuShare(1.0, 0.02, 0.12)
    assert disturbed_note([quiet, quiet, None]) is None
    note = disturbed_note([quiet, stolen, quiet, busy])
    assert note == (
        "CPU not quiet in round 2, 4 of 4: up to 38% stolen by the host and up to 12% used "
        "by other processes; timings from them do not compare with the rest"
    )
    assert disturbed_note([busy, busy], what="run") == (
        "CPU not quiet in run 1, 2 of 2: up to 12% used by other processes; "
        "no timing here is from a quiet machine"
    )
    out = summarize([quiet, None, stolen])
    assert out["disturbed"] == [3] and out["spans"][1] is None
    assert summarize([None, None]) is None


def test_timed_rounds_interleaves_and_measures_each_round():
    from scalar.experiments.bench import timed_rounds

    calls, logs = [], []

    def variant(name):
        def run():
            calls.append(name)
            return 1000

        return run

    samples, cpu = timed_rounds({"a": variant("a"), "b": variant("b")}, 3, logs.append)
    assert calls == ["a", "b"] * 4  # one warm-up call each, then 3 interleaved rounds
    assert {k: len(v) for k, v in samples.items()} == {"a": 3, "b": 3}
    assert all(r > 0 for v in samples.values() for r in v)
    assert len(cpu) == 3 and logs[-1].startswith("round 3/3: a ")
