"""The fixed-rate loop: deadlines, overruns skipped not burst, statistics."""

from __future__ import annotations

import math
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


def _monotonic() -> float:
    import time

    return time.monotonic_ns() * 1e-9


def _unstarted_loop(rate_hz: float, spin_s: float = 0.001) -> FixedRateLoop:
    from sea_daemon.runtime.clock import MonotonicClock

    return FixedRateLoop(lambda now, period: None, rate_hz, MonotonicClock(), spin_s=spin_s)


def test_give_way_returns_at_once_far_from_the_next_wake_up() -> None:
    dut = _unstarted_loop(2.0)
    assert dut.give_way(0.0002) == 0.0  # not running: next_deadline is inf
    dut.next_deadline = _monotonic() + 0.2  # wakes at 0.199 s, far more than 0.2 ms away
    assert dut.give_way(0.0002) == 0.0


def test_give_way_waits_from_the_window_before_the_deadline_until_the_cycle_ends() -> None:
    """Within spin + work of the deadline the caller sleeps until the loop publishes its next
    deadline (what the loop does when a cycle ends), not for the two-period cap."""
    import time

    dut = _unstarted_loop(2.0)  # period 0.5 s: the cap (1 s) is far from the 50 ms below
    deadline = _monotonic() + 0.0005  # inside 1 ms spin + 0.2 ms
    dut.next_deadline = deadline

    def cycle_ends() -> None:
        time.sleep(0.05)
        dut.next_deadline = deadline + dut.period

    threading.Thread(target=cycle_ends).start()
    waited = dut.give_way(0.0002)
    assert dut.next_deadline == deadline + dut.period
    assert 0.05 <= waited < 0.9, waited


def test_give_way_window_is_at_most_half_a_period() -> None:
    """At a high rate the window before a wake-up is capped at half the period, so another
    thread always has the other half: with 2.2 ms of spin + work asked at 2 kHz, a deadline
    2 ms away is outside the window (0.25 ms), while at 10 Hz the same is inside it."""
    fast = _unstarted_loop(2000.0, spin_s=0.0002)
    fast.next_deadline = _monotonic() + 0.002
    assert fast.give_way(0.002) == 0.0
    slow = _unstarted_loop(10.0, spin_s=0.0002)
    slow.next_deadline = _monotonic() + 0.002
    threading.Timer(0.01, lambda: setattr(slow, "next_deadline", math.inf)).start()
    assert slow.give_way(0.002) >= 0.01


def test_give_way_gives_up_after_two_periods_of_a_loop_that_does_not_end_its_cycle() -> None:
    dut = _unstarted_loop(20.0)  # period 50 ms
    dut.next_deadline = _monotonic()  # the cycle "runs" and never ends
    waited = dut.give_way(0.0002)
    assert waited >= 2 * dut.period - 0.001, waited


def test_give_way_never_waits_on_a_simulated_clock() -> None:
    dut = FixedRateLoop(lambda now, period: None, 1000.0, SimClock(), spin_s=0.001)
    dut.next_deadline = 0.0  # in its cycle, on a clock that only moves when advanced
    assert dut.give_way(0.0002) == 0.0


def test_loop_publishes_each_next_deadline_and_inf_once_stopped() -> None:
    clock = SimClock()
    seen: list[float] = []
    dut = FixedRateLoop(lambda now, period: None, 1000.0, clock, spin_s=0.0, disable_gc=False)

    def cycle(now: float, period: float) -> None:
        seen.append(dut.next_deadline)  # during the cycle: the deadline it runs

    dut.cycle = cycle
    dut.run(threading.Event(), max_cycles=3)
    assert seen == pytest.approx([0.0, 0.001, 0.002])
    assert dut.next_deadline == float("inf")
