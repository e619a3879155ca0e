"""The one place that reads the clock: a `Clock` protocol, the monotonic clock and a simulated one.

Everything else is handed `now`. Lockstep tests drive a `SimClock` so they are deterministic and
run many times faster than real time.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """A source of time in seconds and a way to wait until a given time."""

    def now(self) -> float:
        """Current time [s] on this clock's monotonic time base."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Block (or, for a simulated clock, advance) until `deadline` [s]."""
        ...


class MonotonicClock:
    """Wall-clock time from `time.monotonic_ns`, with plain `time.sleep` waits."""

    __slots__ = ()

    def now(self) -> float:
        """Seconds since an arbitrary epoch, never going backwards."""
        return time.monotonic_ns() * 1e-9

    def sleep_until(self, deadline: float) -> None:
        """Sleep until `deadline`; returns at once if it has passed."""
        remaining = deadline - self.now()
        if remaining > 0:
            time.sleep(remaining)


class SimClock:
    """A clock that only moves when told to: `sleep_until` jumps straight to the deadline."""

    __slots__ = ("_now",)

    def __init__(self, start: float = 0.0) -> None:
        self._now = start

    def now(self) -> float:
        """The simulated time [s]."""
        return self._now

    def sleep_until(self, deadline: float) -> None:
        """Advance to `deadline` (never backwards)."""
        if deadline > self._now:
            self._now = deadline

    def advance(self, dt: float) -> None:
        """Advance by `dt` seconds."""
        if dt < 0:
            raise ValueError("a clock does not go backwards")
        self._now += dt
