"""Smoke tests of real SocketCAN on vcan0 (run in the QEMU guest: tools/vm/run.sh).

They check what the daemon relies on from the kernel: python-can's socketcan interface between
two sockets, receive filters applied in the kernel, kernel receive timestamps, burst delivery
without drops, and interoperation with can-utils (cansend, candump).
"""

from __future__ import annotations

import itertools
import re
import shutil
import socket
import struct
import subprocess
import time
from collections.abc import Iterator

import can
import pytest
from can.interfaces.socketcan import SocketcanBus

# struct can_frame: can_id (u32), len (u8), 3 pad bytes, data[8].
CAN_FRAME = struct.Struct("=IB3x8s")
CAN_EFF_FLAG = 0x80000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF
# SO_TIMESTAMPNS/SCM_TIMESTAMPNS on x86-64 (asm-generic/socket.h); not exported by `socket`.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
RECV_TIMEOUT = 5.0  # generous: the guest is emulated (TCG)


def open_bus(channel: str, **kwargs: object) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, ignore_config=True, **kwargs)


@pytest.fixture
def bus_pair(vcan_channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    tx = open_bus(vcan_channel)
    rx = open_bus(vcan_channel)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.fixture
def raw_socket(vcan_channel: str) -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        sock.bind((vcan_channel,))
        sock.settimeout(RECV_TIMEOUT)
        yield sock
    finally:
        sock.close()


def drain(bus: can.BusABC) -> None:
    while bus.recv(timeout=0) is not None:
        pass


def test_round_trip_between_two_buses(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    tx, rx = bus_pair
    sent = [
        can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE0, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
    ]
    for msg in sent:
        tx.send(msg)
    for msg in sent:
        got = rx.recv(timeout=RECV_TIMEOUT)
        assert got is not None, f"frame {msg.arbitration_id:#x} not received"
        assert got.arbitration_id == msg.arbitration_id
        assert got.is_extended_id == msg.is_extended_id
        assert bytes(got.data) == bytes(msg.data)
        assert got.channel == "vcan0"
    # No own-message echo by default on the sending socket.
    assert tx.recv(timeout=0.2) is None


def test_burst_is_delivered_complete_and_in_order(
    bus_pair: tuple[can.BusABC, can.BusABC],
) -> None:
    tx, rx = bus_pair
    assert isinstance(rx, SocketcanBus)
    rcvbuf = rx.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if rcvbuf < 2 * 1024 * 1024:
        pytest.skip(f"receive buffer {rcvbuf} B: raise net.core.rmem_default (the guest sets 8 MiB)")
    count = 1000
    for i in range(count):
        tx.send(can.Message(arbitration_id=0x200, data=struct.pack("<I", i), is_extended_id=False))
    seen = []
    for _ in range(count):
        got = rx.recv(timeout=RECV_TIMEOUT)
        assert got is not None, f"only {len(seen)} of {count} back-to-back frames arrived"
        seen.append(struct.unpack("<I", bytes(got.data))[0])
    assert seen == list(range(count))


def test_kernel_receive_filter_drops_other_ids(
    vcan_channel: str, bus_pair: tuple[can.BusABC, can.BusABC], raw_socket: socket.socket
) -> None:
    tx, _ = bus_pair
    # Kernel filter on a raw socket: only standard id 0x123 (EFF bit in the mask: not 0x123 EFF).
    raw_socket.setsockopt(
        socket.SOL_CAN_RAW,
        socket.CAN_RAW_FILTER,
        struct.pack("=II", 0x123, CAN_SFF_MASK | CAN_EFF_FLAG),
    )
    tx.send(can.Message(arbitration_id=0x124, data=b"\xaa", is_extended_id=False))
    tx.send(can.Message(arbitration_id=0x123, data=b"\xbb", is_extended_id=True))
    tx.send(can.Message(arbitration_id=0x123, data=b"\xcc", is_extended_id=False))
    tx.send(can.Message(arbitration_id=0x523, data=b"\xdd", is_extended_id=False))
    can_id, length, data = CAN_FRAME.unpack(raw_socket.recv(CAN_FRAME.size))
    assert (can_id, data[:length]) == (0x123, b"\xcc")
    raw_socket.settimeout(0.3)
    with pytest.raises(TimeoutError):
        raw_socket.recv(CAN_FRAME.size)

    # python-can passes can_filters to the kernel too: the bus gets only the matching frame.
    filtered = open_bus(vcan_channel, can_filters=[{"can_id": 0x321, "can_mask": 0x7FF}])
    try:
        tx.send(can.Message(arbitration_id=0x320, data=b"\x01", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x321, data=b"\x02", is_extended_id=False))
        got = filtered.recv(timeout=RECV_TIMEOUT)
        assert got is not None
        assert got.arbitration_id == 0x321
        assert filtered.recv(timeout=0.3) is None
    finally:
        filtered.shutdown()


def test_kernel_timestamps_present_and_monotonic(
    bus_pair: tuple[can.BusABC, can.BusABC], raw_socket: socket.socket
) -> None:
    tx, rx = bus_pair
    # The kernel attaches SCM_TIMESTAMPNS ancillary data when asked.
    raw_socket.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    before = time.time()
    tx.send(can.Message(arbitration_id=0x42, data=b"\x00", is_extended_id=False))
    _, ancdata, _, _ = raw_socket.recvmsg(CAN_FRAME.size, socket.CMSG_SPACE(16))
    stamps = [
        struct.unpack("=qq", cdata[:16])
        for level, ctype, cdata in ancdata
        if level == socket.SOL_SOCKET and ctype == SO_TIMESTAMPNS
    ]
    assert stamps, f"no SCM_TIMESTAMPNS in ancillary data: {ancdata!r}"
    sec, nsec = stamps[0]
    assert before - 1.0 <= sec + nsec * 1e-9 <= time.time() + 1.0

    # python-can reads the same kernel timestamps: present, in range and non-decreasing.
    drain(rx)
    start = time.time()
    for i in range(50):
        tx.send(can.Message(arbitration_id=0x43, data=bytes([i]), is_extended_id=False))
    times = []
    for _ in range(50):
        got = rx.recv(timeout=RECV_TIMEOUT)
        assert got is not None
        times.append(got.timestamp)
    end = time.time()
    assert all(start - 1.0 <= t <= end + 1.0 for t in times), (start, times, end)
    assert all(b >= a for a, b in itertools.pairwise(times)), times
    assert times[-1] > times[0]


def need_can_utils() -> None:
    missing = [tool for tool in ("cansend", "candump") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"can-utils not installed ({', '.join(missing)}): apt-get install can-utils")


def test_cansend_frame_reaches_python_can(vcan_channel: str) -> None:
    need_can_utils()
    rx = open_bus(vcan_channel)
    try:
        subprocess.run(["cansend", vcan_channel, "123#DEADBEEF"], check=True, timeout=30)
        got = rx.recv(timeout=RECV_TIMEOUT)
        assert got is not None
        assert (got.arbitration_id, got.is_extended_id) == (0x123, False)
        assert bytes(got.data) == b"\xde\xad\xbe\xef"

        subprocess.run(["cansend", vcan_channel, "12345678#01"], check=True, timeout=30)
        got = rx.recv(timeout=RECV_TIMEOUT)
        assert got is not None
        assert (got.arbitration_id, got.is_extended_id) == (0x12345678, True)
        assert bytes(got.data) == b"\x01"
    finally:
        rx.shutdown()


def test_python_can_frame_is_captured_by_candump(vcan_channel: str) -> None:
    need_can_utils()
    tx = open_bus(vcan_channel)
    # -L: log format; -n 1: exit after one frame; -T: give up after 20 s of silence.
    dump = subprocess.Popen(
        ["candump", "-L", "-n", "1", "-T", "20000", f"{vcan_channel},321:7FF"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # candump's start-up time is unknown: repeat the frame until it has caught one.
        deadline = time.monotonic() + 30.0
        msg = can.Message(arbitration_id=0x321, data=bytes(range(1, 9)), is_extended_id=False)
        while dump.poll() is None and time.monotonic() < deadline:
            tx.send(msg)
            time.sleep(0.05)
        out, err = dump.communicate(timeout=10)
    finally:
        if dump.poll() is None:
            dump.kill()
            dump.wait()
        tx.shutdown()
    assert dump.returncode == 0, err
    line = out.strip()
    assert re.fullmatch(r"\(\d+\.\d{6}\) vcan0 321#0102030405060708", line), line
