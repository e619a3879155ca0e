"""Per-cycle telemetry: one tuple per control cycle in a fixed-size ring, read by cursors.

The loop writes a tuple and bumps a counter (no lock, no allocation beyond the tuple); every
reader (recorder, API subscribers, lockstep reports) keeps its own cursor and learns how many
records it lost when it fell more than a ring behind. So a slow reader never blocks the loop
and never grows a queue: its losses are counted instead.
"""

from __future__ import annotations

from typing import Any, Protocol

from sea_daemon.telemetry_fields import FIELD_INDEX, FIELDS

__all__ = ["FIELDS", "FIELD_INDEX", "Cursor", "Ring", "TelemetryRing"]


class TelemetryRing:
    """Fixed-size ring of records with a monotonically increasing write count."""

    __slots__ = ("_buf", "count", "size")

    def __init__(self, size: int) -> None:
        self.size = size
        self._buf: list[Any] = [None] * size
        self.count = 0

    def prefill(self, width: int) -> None:
        """Fill the unused slots with records of `width` distinct floats, so the memory a full
        ring holds is taken at start, not during the first minute of the loop (the daemon's RSS
        then stays flat; a placeholder is never read: readers stop at `count`)."""
        for i in range(self.count, self.size):
            self._buf[i] = tuple([float(i + k) + 0.5 for k in range(width)])

    def push(self, record: tuple[Any, ...]) -> None:
        """Append one record (the loop's only call)."""
        self._buf[self.count % self.size] = record
        self.count += 1

    def get(self, i: int) -> tuple[Any, ...] | None:
        """Record number `i` (in one process a record is never torn; the caller keeps `i` within
        the last `size`)."""
        rec: tuple[Any, ...] = self._buf[i % self.size]
        return rec

    def latest(self) -> tuple[Any, ...] | None:
        """The newest record, or None before the first."""
        return self.get(self.count - 1) if self.count else None

    def cursor(self, from_now: bool = True) -> Cursor:
        """A reader starting at the newest record (or at the oldest kept one)."""
        start = self.count if from_now else max(0, self.count - self.size)
        return Cursor(self, start)


class Ring(Protocol):
    """What a cursor reads: this module's ring, or a shared-memory one (`service.shm`)."""

    @property
    def count(self) -> int: ...

    @property
    def size(self) -> int: ...

    def get(self, i: int) -> tuple[Any, ...] | None: ...


class Cursor:
    """One reader's position in a ring, with its count of records lost to overwriting."""

    __slots__ = ("lost", "position", "ring")

    def __init__(self, ring: Ring, position: int) -> None:
        self.ring = ring
        self.position = position
        self.lost = 0

    def read(self, max_records: int = 1 << 30) -> list[tuple[Any, ...]]:
        """Every record written since the last read (at most `max_records`)."""
        ring = self.ring
        end = ring.count
        if end <= self.position:
            return []  # nothing new (and a cursor never goes back, whatever it is told)
        oldest = end - ring.size + 1  # the slot being written may be the oldest: skip it
        if self.position < oldest:
            self.lost += oldest - self.position
            self.position = oldest
        stop = min(end, self.position + max_records)
        got = [ring.get(i) for i in range(self.position, stop)]
        out = [r for r in got if r is not None]
        self.lost += len(got) - len(out)  # overtaken while reading (a shared ring only)
        self.position = stop
        return out

    def skip_to_end(self) -> None:
        """Jump to the newest record without reading (a reader that only wants new data)."""
        self.position = self.ring.count

    @property
    def behind(self) -> int:
        """Records written but not yet read."""
        return self.ring.count - self.position


def as_dict(record: tuple[Any, ...]) -> dict[str, Any]:
    """A record as a name -> value mapping (for JSON)."""
    return dict(zip(FIELDS, record, strict=True))
