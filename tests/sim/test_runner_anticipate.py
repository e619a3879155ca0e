"""The simulator's anticipation (`run_realtime(anticipate_s=...)`): awake when the host's next
frame is due, and never polling past its window."""

from __future__ import annotations

import sys
import threading
import time

import can

from sea_daemon.runtime.clock import MonotonicClock
from sea_daemon.sim.loopback import LoopbackBus
from sea_daemon.sim.runner import _anticipate


def test_a_frame_that_comes_in_the_window_is_taken_at_once() -> None:
    clock = MonotonicClock()
    host, board = LoopbackBus("anticipate-1"), LoopbackBus("anticipate-1")
    # the sender is a thread here: let it have the GIL while the poll spins (the daemon sets
    # 200 us too; across processes, as `sea daemon --sim` runs it, there is no GIL to share)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    try:
        now = clock.now()
        expected = now + 0.01
        timer = threading.Timer(0.0095, lambda: host.send(can.Message(arbitration_id=0x80, data=b"")))
        timer.start()
        frame = _anticipate(board, clock, now, expected, 0.002, now + 1.0)
        taken = clock.now()
        timer.join()
    finally:
        sys.setswitchinterval(interval)
        host.shutdown()
        board.shutdown()
    assert frame is not None and frame.arbitration_id == 0x80
    assert taken - now < expected - now + 0.002  # not held until the window closes


def test_no_frame_ends_the_poll_at_the_window_or_the_next_timer() -> None:
    clock = MonotonicClock()
    board = LoopbackBus("anticipate-2")
    try:
        now = clock.now()
        assert _anticipate(board, clock, now, now + 0.01, 0.002, now + 1.0) is None
        window = clock.now() - now
        now = clock.now()
        assert _anticipate(board, clock, now, now + 0.01, 0.005, now + 0.011) is None
        to_timer = clock.now() - now
    finally:
        board.shutdown()
    assert 0.012 - 1e-3 <= window < 0.05  # expected + margin, then back to the usual wait
    assert 0.011 - 1e-3 <= to_timer < 0.05  # the next board timer comes first


def test_polling_costs_only_the_window() -> None:
    """Ten 1 ms-period windows of +-0.2 ms with no frame: about 4 ms of CPU, not 10."""
    clock = MonotonicClock()
    board = LoopbackBus("anticipate-3")
    cpu0 = time.thread_time()
    try:
        for _ in range(10):
            now = clock.now()
            _anticipate(board, clock, now, now + 0.001, 0.0002, now + 1.0)
    finally:
        board.shutdown()
    assert time.thread_time() - cpu0 < 0.008
