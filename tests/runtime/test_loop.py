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
