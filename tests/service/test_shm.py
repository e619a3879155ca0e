"""Shared-memory rings: records round-trip, readers count what they lost, a torn or
overwritten record is never returned, and the CAN ring gives the recorder its entries."""

from __future__ import annotations

import mmap
import sys

import can

from sea_daemon.service.shm import (
    CAN_RING_FRAMES,
    TELEMETRY_FORMAT,
    ShmCanRing,
    ShmRing,
    layout,
    make_buffer,
    map_buffer,
    ring_bytes,
)
from sea_daemon.service.telemetry import FIELD_INDEX, FIELDS


def _record(i: int) -> tuple[float | int, ...]:
    ints = {"cycle", "lifecycle", "drive_state", "trip", "estimator", "flags", "profile_cycle"}
    return tuple(i if name in ints else i + 0.5 for name in FIELDS)


def test_records_round_trip_with_their_types() -> None:
    buf = mmap.mmap(-1, ring_bytes(TELEMETRY_FORMAT, 16))
    dut = ShmRing(buf, 0, TELEMETRY_FORMAT, 16, create=True)
    cur = dut.cursor()
    for i in range(5):
        dut.push(_record(i))
    rows = cur.read()
    assert rows == [_record(i) for i in range(5)]
    assert isinstance(rows[0][FIELD_INDEX["cycle"]], int) and isinstance(rows[0][0], float)
    assert dut.latest() == _record(4) and cur.behind == 0


def test_a_reader_a_ring_behind_counts_its_losses() -> None:
    buf = mmap.mmap(-1, ring_bytes(TELEMETRY_FORMAT, 8))
    dut = ShmRing(buf, 0, TELEMETRY_FORMAT, 8, create=True)
    cur = dut.cursor()
    for i in range(20):
        dut.push(_record(i))
    rows = cur.read()
    assert cur.lost == 13 and [r[FIELD_INDEX["cycle"]] for r in rows] == list(range(13, 20))


def test_an_overwritten_slot_is_lost_not_returned() -> None:
    buf = mmap.mmap(-1, ring_bytes(TELEMETRY_FORMAT, 4))
    dut = ShmRing(buf, 0, TELEMETRY_FORMAT, 4, create=True)
    for i in range(4):
        dut.push(_record(i))
    assert dut.get(1) == _record(1)
    dut.push(_record(4))  # slot 0 now holds record 4
    assert dut.get(0) is None and dut.get(4) == _record(4)
    # a half-written record: its sequence numbers disagree
    stride = (len(buf) - 64) // 4
    buf[64 + 2 * stride] = 0xFF
    assert dut.get(2) is None


def test_a_second_mapping_of_the_memfd_sees_the_writer() -> None:
    nbytes, tel_at, _ = layout(1024)
    fd, writer_buf = make_buffer(nbytes)
    writer = ShmRing(writer_buf, tel_at, TELEMETRY_FORMAT, 1024, create=True)
    reader = ShmRing(map_buffer(fd), tel_at, TELEMETRY_FORMAT, 1024, create=False)
    writer.push(_record(7))
    assert reader.latest() == _record(7) and reader.count == 1


def test_the_can_ring_gives_recorder_entries() -> None:
    nbytes, _, can_at = layout(1024)
    buf = mmap.mmap(-1, nbytes)
    dut = ShmCanRing(buf, can_at, CAN_RING_FRAMES, create=True)
    cur = dut.ring.cursor()
    rx = can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False, timestamp=12.5)
    dut.push([rx], [(0x201, b"\xaa" * 8)], 1.25)
    entries = cur.read()
    assert entries == [
        (1.25, True, [(0x181, b"\x01\x02\x03", False, False, False, 3, 12.5)]),
        (1.25, False, [(0x201, b"\xaa" * 8)]),
    ]


def test_the_count_is_one_native_word_and_a_cursor_never_goes_back() -> None:
    buf = mmap.mmap(-1, ring_bytes(TELEMETRY_FORMAT, 8))
    dut = ShmRing(buf, 0, TELEMETRY_FORMAT, 8, create=True)
    for i in range(3):
        dut.push(_record(i))
    assert int.from_bytes(buf[24:32], sys.byteorder) == 3  # a whole word, the host's byte order
    cur = dut.cursor(from_now=False)
    assert len(cur.read()) == 3
    buf[24:32] = (1).to_bytes(8, sys.byteorder)  # a count seen going back (a torn read)
    assert cur.read() == [] and cur.position == 3  # nothing read twice
