"""The fixed-rate loop: deadlines, overruns skipped not burst, statistics."""

from __future__ import annotations

import threading

import pytest

from sea_daemon.runtime.clock import SimClock
from sea_daemon.runtime.loop import FixedRateLoop, LoopStats


def test_loop_runs_at_absolute_deadlines_and_skips_missed_cycles() -> None:
    clock = SimClock()
    times: list[float] = []

    def cycle(now: float, period: float) -> None:
        times.append(now)
        if len(times) == 3:
            clock.advance(0.0035)  # a cycle that takes 3.5 periods

    dut = FixedRateLoop(cycle, 1000.0, clock, spin_s=0.0, disable_gc=False)
    dut.run(threading.Event(), max_cycles=6)
    assert times[:3] == pytest.approx([0.0, 0.001, 0.002])
    # the overrun skips the deadlines at 3, 4 and 5 ms: no burst of late cycles
    assert times[3:] == pytest.approx([0.006, 0.007, 0.008])
    assert (dut.stats.overruns, dut.stats.missed) == (1, 3)
    assert dut.stats.miss_rate == pytest.approx(3 / 9)


def test_stats_percentiles() -> None:
    dut = LoopStats(size=1000)
    for i in range(1000):
        dut.record(i * 1e-6, 2 * i * 1e-6)
    lat = dut.lateness_dist()
    assert (lat.p50_us, lat.p99_us, lat.max_us) == pytest.approx((499, 989, 999))
    assert dut.work_dist().max_us == pytest.approx(1998)


def test_read_ahead_runs_once_per_cycle_before_its_deadline() -> None:
    """On the real clock: read_ahead(now) once per cycle, as the spin phase starts, before the
    deadline; its time goes to LoopStats.read_ahead, not into the work time."""
    import time

    from sea_daemon.runtime.clock import MonotonicClock

    calls: list[float] = []
    deadlines: list[float] = []

    def read_ahead(now: float) -> None:
        calls.append(now)
        time.sleep(0.0002)  # 200 us of reading: in read_ahead, not in work

    stats = LoopStats(64)
    loop = FixedRateLoop(
        lambda now, period: deadlines.append(now),
        200.0,
        MonotonicClock(),
        spin_s=0.001,
        stats=stats,
        read_ahead=read_ahead,
    )
    loop.run(threading.Event(), max_cycles=20)
    assert len(deadlines) == 20
    # every cycle but the first (its deadline is the start) was read ahead, before its deadline
    ahead = [c for c in calls if any(0.0 < d - c <= 0.0015 for d in deadlines)]
    assert len(ahead) == len(calls) >= 15
    times = list(stats.read_ahead)[:20]
    assert sum(1 for t in times if t >= 0.0002) >= 15
    assert sorted(stats.work[:20])[10] < 0.0002  # the 200 us of reading is not in the work


def test_read_ahead_is_skipped_after_an_oversleep(monkeypatch: pytest.MonkeyPatch) -> None:
    """A wake-up already past the deadline leaves the reading to the cycle (its `now` is the
    deadline: frames read later would be stamped after it)."""
    import time
    import types

    from sea_daemon.runtime import loop as loop_module
    from sea_daemon.runtime.clock import MonotonicClock

    calls: list[float] = []
    deadlines: list[float] = []
    oversleep = types.SimpleNamespace(
        sleep=lambda s: time.sleep(s + 0.015), monotonic_ns=time.monotonic_ns
    )  # every coarse sleep ends 15 ms late: past the 10 ms period's deadline
    monkeypatch.setattr(loop_module, "time", oversleep)
    loop = FixedRateLoop(
        lambda now, period: deadlines.append(now),
        100.0,
        MonotonicClock(),
        spin_s=0.001,
        read_ahead=calls.append,
    )
    loop.run(threading.Event(), max_cycles=10)
    assert len(calls) < len(deadlines)  # the overslept waits read nothing ahead
    for c in calls:  # and whatever was read ahead was read before its cycle's deadline
        assert c < min(d for d in deadlines if d > c - 1e-9)
