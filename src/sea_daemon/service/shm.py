"""Rings in shared memory: what the loop process writes and the service process reads.

A ring is a header (its size and a write count) and `size` fixed-width records packed with
`struct`. The loop writes slot `count % size` and then bumps the count: it never takes a lock,
never allocates and never waits for a reader. Each record carries its own sequence number at
both ends, so a reader that was overtaken while copying (the writer reused the slot) sees the
numbers disagree and counts the record as lost instead of returning a torn one. Readers keep
their own `telemetry.Cursor`, as on the in-process `telemetry.TelemetryRing`, whose interface
this shares (`push`, `get`, `latest`, `cursor`, `count`, `size`): the recorder and the API read either.

The memory is an anonymous `memfd` (`make_buffer`) whose descriptor the service passes to the
loop process; both map it. In the daemon's thread mode both sides map the same buffer.
"""

from __future__ import annotations

import mmap
import os
import struct
from typing import Any

from sea_daemon.service.telemetry import FIELDS, Cursor

HEADER = struct.Struct("<QQQQ")  # magic, size, record bytes, write count
#: The write count in native format ("@", memcpy of one 8-byte word, 8-byte aligned here): one
#: store and one load. A "<Q" is packed byte by byte, so a reader could see half an update (under
#: QEMU's emulation it did: a count that went back made a reader read 1,225 records twice).
_COUNT = struct.Struct("@Q")
HEADER_BYTES = 64
COUNT_OFFSET = 24
MAGIC = 0x5345_4152_494E_4731  # "SEARING1"

#: The telemetry record: integers where the field is a code or a count, floats elsewhere.
_INT_FIELDS = {"cycle", "lifecycle", "drive_state", "trip", "estimator", "flags", "profile_cycle"}
TELEMETRY_FORMAT = "".join("q" if name in _INT_FIELDS else "d" for name in FIELDS)
#: One CAN frame: loop time [s], bus timestamp [s], id, flags (CAN_*), dlc, data length, data.
CAN_FORMAT = "ddIBBB64s"
CAN_RX, CAN_EXTENDED, CAN_ERROR, CAN_REMOTE = 1, 2, 4, 8
#: The CAN ring's size in frames (a few per cycle: about 1 s at 1 kHz).
CAN_RING_FRAMES = 4096


def ring_bytes(record_format: str, size: int) -> int:
    """Bytes a ring of `size` records of `record_format` takes, header included."""
    return HEADER_BYTES + size * struct.calcsize("<Q" + record_format + "Q")


def make_buffer(nbytes: int, name: str = "sea-rings") -> tuple[int, mmap.mmap]:
    """An anonymous shared-memory file of `nbytes` and its mapping: (fd, buffer)."""
    fd = os.memfd_create(name, 0)
    os.ftruncate(fd, nbytes)
    return fd, mmap.mmap(fd, nbytes)


def map_buffer(fd: int) -> mmap.mmap:
    """Map a shared-memory file received from the other process (its whole length)."""
    return mmap.mmap(fd, os.fstat(fd).st_size)


class ShmRing:
    """A ring of fixed-width records at `offset` in a shared buffer (writer and readers alike)."""

    __slots__ = ("_buf", "_pack", "_record", "_records_at", "_stride", "_written", "offset", "size")

    def __init__(self, buf: Any, offset: int, record_format: str, size: int, create: bool) -> None:
        if (offset + COUNT_OFFSET) % 8:
            raise ValueError(f"shared ring at {offset}: its count must be 8-byte aligned")
        self._buf = buf
        self.offset = offset
        self._record = struct.Struct("<Q" + record_format + "Q")
        self._stride = self._record.size
        self._records_at = offset + HEADER_BYTES
        self._pack = self._record.pack_into
        if create:
            HEADER.pack_into(buf, offset, MAGIC, size, self._stride, 0)
            self.size = size
        else:
            magic, size_found, stride, _ = HEADER.unpack_from(buf, offset)
            if magic != MAGIC or stride != self._stride:
                raise ValueError("shared ring: layout does not match (another sea-daemon version?)")
            self.size = int(size_found)
        self._written = self.count  # the writer's own count (one process writes a ring)

    @property
    def nbytes(self) -> int:
        """Bytes the ring occupies from `offset`."""
        return HEADER_BYTES + self.size * self._stride

    @property
    def count(self) -> int:
        """Records written since the ring was made."""
        value: int = _COUNT.unpack_from(self._buf, self.offset + COUNT_OFFSET)[0]
        return value

    def push(self, record: tuple[Any, ...]) -> None:
        """Append one record (the loop's only call: one pack, one count update)."""
        n = self._written
        self._pack(self._buf, self._records_at + (n % self.size) * self._stride, n, *record, n)
        self._written = n + 1
        _COUNT.pack_into(self._buf, self.offset + COUNT_OFFSET, n + 1)

    def get(self, i: int) -> tuple[Any, ...] | None:
        """Record number `i`, or None when it was overwritten (or torn) meanwhile."""
        values = self._record.unpack_from(self._buf, self._records_at + (i % self.size) * self._stride)
        if values[0] != i or values[-1] != i:
            return None
        return values[1:-1]

    def latest(self) -> tuple[Any, ...] | None:
        """The newest record, or None before the first."""
        n = self.count
        return self.get(n - 1) if n else None

    def cursor(self, from_now: bool = True) -> Cursor:
        """A reader starting at the newest record (or at the oldest kept one)."""
        n = self.count
        return Cursor(self, n if from_now else max(0, n - self.size))


class ShmCanRing:
    """Raw CAN frames, one record each, in a shared ring; `ring.cursor().read()` gives the
    recorder's entries `(now, is_rx, [frame])` (rx frames as plain 7-tuples)."""

    __slots__ = ("ring",)

    def __init__(self, buf: Any, offset: int, size: int, create: bool) -> None:
        self.ring = _CanFrames(buf, offset, CAN_FORMAT, size, create)

    def push(self, frames_in: list[Any], frames_out: list[tuple[int, bytes]], now: float) -> None:
        """Called by the engine each cycle: one record per frame in and out."""
        push = self.ring.push
        for m in frames_in:
            flags = (
                CAN_RX
                | (CAN_EXTENDED if m.is_extended_id else 0)
                | (CAN_ERROR if m.is_error_frame else 0)
                | (CAN_REMOTE if m.is_remote_frame else 0)
            )
            data = bytes(m.data)
            push((now, m.timestamp, m.arbitration_id, flags, m.dlc, len(data), data))
        for fid, data in frames_out:
            push((now, now, fid, 0, len(data), len(data), data))


class _CanFrames(ShmRing):
    """The CAN ring's records turned back into recorder entries."""

    __slots__ = ()

    def cursor(self, from_now: bool = True) -> Cursor:
        n = self.count
        return _CanCursor(self, n if from_now else max(0, n - self.size))


class _CanCursor(Cursor):
    __slots__ = ()

    def read(self, max_records: int = 1 << 30) -> list[tuple[Any, ...]]:
        out: list[tuple[Any, ...]] = []
        for now, ts, fid, flags, dlc, length, data in super().read(max_records):
            payload = data[:length]
            if flags & CAN_RX:
                frame: tuple[Any, ...] = (
                    fid,
                    payload,
                    bool(flags & CAN_EXTENDED),
                    bool(flags & CAN_ERROR),
                    bool(flags & CAN_REMOTE),
                    dlc,
                    ts,
                )
                out.append((now, True, [frame]))
            else:
                out.append((now, False, [(fid, payload)]))
        return out


def layout(telemetry_size: int) -> tuple[int, int, int]:
    """(bytes in all, telemetry ring offset, CAN ring offset) of the daemon's shared buffer."""
    tel = ring_bytes(TELEMETRY_FORMAT, telemetry_size)
    can = ring_bytes(CAN_FORMAT, CAN_RING_FRAMES)
    return tel + can, 0, tel
