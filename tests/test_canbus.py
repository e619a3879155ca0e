"""CanBus on python-can's virtual bus: error-frame tracking (bus-off, error passive) and filters.

The SocketCAN side of the same behaviour (kernel filters, error frames sent by cansend, a link
going down) is tested against a real kernel in tests/socketcan; these run everywhere.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import can
import pytest

from sea_daemon.canbus import CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL, CAN_ERR_RESTARTED, CanBus


@pytest.fixture
def pair(request: pytest.FixtureRequest) -> Iterator[tuple[CanBus, can.BusABC]]:
    channel = f"sea-canbus-{os.getpid()}-{request.node.name}"
    bus = CanBus("virtual", channel)
    peer = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        yield bus, peer
    finally:
        bus.close()
        peer.shutdown()


def error_frame(cls: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(arbitration_id=cls, data=data, is_error_frame=True, is_extended_id=False)


def test_error_frames_track_passive_bus_off_and_restart(pair: tuple[CanBus, can.BusABC]) -> None:
    bus, peer = pair
    assert bus.state == "ACTIVE" and not bus.bus_off
    peer.send(error_frame(CAN_ERR_CRTL | CAN_ERR_CNT, bytes([0, 0x20, 0, 0, 0, 0, 130, 7])))
    frames = bus.drain()
    assert len(frames) == 1 and frames[0].is_error_frame
    assert bus.state == "PASSIVE" and bus.error_counters == (130, 7) and bus.error_frames == 1
    peer.send(error_frame(CAN_ERR_BUSOFF))
    bus.drain()
    assert bus.bus_off and bus.state == "ERROR"
    peer.send(error_frame(CAN_ERR_CRTL, bytes([0, 0x40, 0, 0, 0, 0, 0, 0])))  # back to active
    bus.drain()
    assert bus.state == "ERROR", "bus-off ends only with a restart"
    peer.send(error_frame(CAN_ERR_RESTARTED))
    assert bus.recv(1.0) is not None
    assert not bus.bus_off and bus.state == "ACTIVE" and bus.error_frames == 4
    assert bus.last_error_frame.startswith("0x100#")


def test_receive_ids_are_kernel_only(pair: tuple[CanBus, can.BusABC]) -> None:
    """Off SocketCAN no filter is set: a software filter would cut a non-blocking drain short at
    the first filtered-out frame, so everything is delivered (and counted by the actuator)."""
    bus, peer = pair
    assert bus.set_receive_ids({0x182, 0x001}) is False
    for fid in (0x123, 0x182, 0x183, 0x001):
        peer.send(can.Message(arbitration_id=fid, data=b"\x00", is_extended_id=False))
    got = bus.drain()
    assert [m.arbitration_id for m in got] == [0x123, 0x182, 0x183, 0x001]
    # what a software filter would do to the same drain
    peer.send(can.Message(arbitration_id=0x123, data=b"", is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x182, data=b"", is_extended_id=False))
    bus.raw.set_filters([{"can_id": 0x182, "can_mask": 0x7FF, "extended": False}])
    assert bus.drain() == []
