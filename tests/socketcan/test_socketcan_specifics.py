"""What the daemon relies on from SocketCAN, checked against the running daemon process.

- Kernel receive filters: the daemon's socket carries one exact-id filter per frame id it
  handles (visible in /proc/net/can/rcvlist_fil); frames of other ids never reach it.
- Timestamps: python-can gives each frame the kernel's receive time (CLOCK_REALTIME). The daemon
  deliberately measures sample ages on its own monotonic clock from the cycle that read the
  frame (PROTOCOL.md section 5), so a wall-clock step cannot fake or hide staleness and a late
  loop is left to the overrun supervisor; the test shows both clocks.
- Broadcast manager: not used. Every DRIVE_CMD and SYNC is sent by the loop itself, so a dead or
  stuck loop goes silent and the drive's watchdog acts (test_two_process checks the silence).
- Error frames: counted; error-passive reported; bus-off trips (BUS_OFF) and clears only after
  the controller restarted.
- The bus going down (`ip link set vcan0 down`) while torque is commanded: BUS_ERROR trip, safe
  state (Enable=0, zero torque), the simulated drive faults on its watchdog; when the link is up
  again the trip clears and the actuator can be enabled again.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import can
import pytest
from socketcan_helpers import (
    SLOW,
    Bench,
    DaemonProc,
    candump,
    cansend,
    enable,
    hold_torque,
    ip_link,
    need_tools,
    tripped,
    wait_for,
)

from sea_daemon.canbus import CanBus
from sea_daemon.config import Config
from sea_daemon.devices.actuator import Actuator
from sea_daemon.errors import ApiError
from sea_daemon.protocol.codec import load_codec
from sea_daemon.protocol.messages import DriveCmd, MotorFb, SpringFb

RCVLIST = Path("/proc/net/can/rcvlist_fil")
ROW = re.compile(r"^\s*(\S+)\s+([0-9a-fA-F]+)\s+([0-9a-fA-F]+)\s+\S+\s+(\S+)\s+(\d+)\s+(\S+)")


@pytest.fixture
def active(bench: Bench) -> DaemonProc:
    """The bench daemon active, holding 1.5 N m."""
    d = bench.daemon
    assert d is not None
    enable(d)
    hold_torque(d, 1.5)
    return d


def kernel_filters(channel: str) -> dict[str, set[tuple[int, int]]]:
    """Per socket (its kernel address): the (can_id, can_mask) filters on `channel`."""
    out: dict[str, set[tuple[int, int]]] = {}
    for line in RCVLIST.read_text().splitlines():
        m = ROW.match(line)
        if m and m[1] == channel and m[6] == "raw":
            out.setdefault(m[4], set()).add((int(m[2], 16), int(m[3], 16)))
    return out


def test_daemon_socket_has_exact_kernel_filters(active: DaemonProc) -> None:
    """The daemon's socket holds exactly one 11-bit exact-match filter per id it handles, and
    frames of other ids (standard, extended, unknown to the protocol) never reach it."""
    need_tools("cansend")
    expected = {(fid, 0x800007FF) for fid in Actuator(Config(), load_codec()).receive_ids()}
    sockets = kernel_filters("vcan0")
    assert expected in sockets.values(), f"no socket with the daemon's filters: {sockets}"
    before = active.status()["frames"]
    for frame in ("123#01", "7FF#", "185#0102030405060708", "102#0000000000000000", "12345182#00"):
        cansend("vcan0", frame)  # 0x102 DRIVE_CMD is for the drive, 12345182 an extended id
    # a frame the daemon does handle, to know the ones above had their chance to arrive
    cansend("vcan0", "182#01")
    after = wait_for(
        lambda: (f := active.status()["frames"])["bad_length"] > before["bad_length"] and f,
        10.0 * SLOW,
        "the marker frame",
        (active.proc,),
    )
    assert after["unknown_id"] == before["unknown_id"] == 0, after


def test_kernel_timestamps_present_but_ages_use_the_host_clock() -> None:
    """Frames carry the kernel's receive time (wall clock); a frame that waited in the socket is
    old by that clock, but the host's age starts when its loop reads it (monotonic). On vcan1,
    where the bench's simulator is not talking."""
    vcan_channel = "vcan1"
    codec = load_codec()
    act = Actuator(Config(), codec)
    rx = CanBus("socketcan", vcan_channel, receive_ids=act.receive_ids(), receive_buffer_bytes=1 << 20)
    tx = can.Bus(interface="socketcan", channel=vcan_channel, ignore_config=True)
    try:
        rx.drain()
        sent_at = time.time()
        for msg in (MotorFb(100, 0.0, 1), SpringFb(0.0, 0, 1)):
            fid, data = codec.encode(msg)
            tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        wait = 0.3
        time.sleep(wait)
        frames = wait_for(lambda: rx.drain(), 10.0 * SLOW, "frames")
        read_at = time.time()
        now = time.monotonic()
        for f in frames:
            assert sent_at - 0.5 <= f.timestamp <= read_at  # kernel receive time, CLOCK_REALTIME
            assert read_at - f.timestamp >= wait - 0.01  # it waited in the socket
        act.ingest(frames, now)
        assert act.drive.age(now) == 0.0 and act.spring.age(now) == 0.0  # from the host's read
        assert act.drive.position_counts == 100
    finally:
        rx.close()
        tx.shutdown()


def test_canbus_fast_path_matches_python_can() -> None:
    """CanBus reads and writes python-can's SocketCAN socket directly: every kind of frame comes
    out as python-can would build it (ids, flags, data, kernel timestamp), and frames it sends
    are seen by python-can. On vcan1, where the bench is not talking."""
    rx = CanBus("socketcan", "vcan1")
    ref = can.Bus(interface="socketcan", channel="vcan1", ignore_config=True)
    tx = can.Bus(interface="socketcan", channel="vcan1", ignore_config=True)
    sent = [
        can.Message(arbitration_id=0x182, data=bytes(range(7)), is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE0, data=b"\x01\x02", is_extended_id=True),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True),
    ]
    try:
        for msg in sent:
            tx.send(msg)
        got = wait_for(lambda: (g := rx.drain()) and g, 10.0 * SLOW, "frames")
        while len(got) < len(sent):
            got += rx.drain()
        want = [ref.recv(5.0 * SLOW) for _ in sent]
        for g, w in zip(got, want, strict=True):
            assert w is not None
            assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame, g.is_error_frame) == (
                w.arbitration_id,
                w.is_extended_id,
                w.is_remote_frame,
                w.is_error_frame,
            )
            assert g.dlc == w.dlc and (g.is_remote_frame or bytes(g.data) == bytes(w.data))
            assert abs(g.timestamp - w.timestamp) < 1e-3  # the same kernel receive time
        assert rx.bus_off and rx.error_frames == 1  # the error frame's class was bus-off
        rx.send(0x102, bytes(range(8)))
        echo = ref.recv(5.0 * SLOW)
        assert echo is not None and echo.arbitration_id == 0x102 and bytes(echo.data) == bytes(range(8))
        assert rx.sent == 1 and rx.received == len(sent)
    finally:
        rx.close()
        ref.shutdown()
        tx.shutdown()


def test_running_daemon_sample_ages_stay_within_a_few_periods(active: DaemonProc) -> None:
    """The live daemon's per-cycle sample ages (telemetry) stay at most a few periods."""
    st = active.status()
    period_us = 1e6 / st["rate_hz"]
    tel = st["telemetry"]
    for key in ("age_drive_us", "age_spring_us", "age_tsensor_us"):
        assert 0.0 <= tel[key] <= 20 * period_us * SLOW, (key, tel[key])


def test_error_frames_passive_and_bus_off(active: DaemonProc) -> None:
    """Error frames reach the daemon through its filters: error-passive is reported, bus-off
    trips BUS_OFF into the safe state, and clearing is refused until the controller restarted."""
    need_tools("cansend")
    try:
        # CAN_ERR_FLAG | CAN_ERR_CRTL, data[1] = CAN_ERR_CRTL_RX_PASSIVE
        cansend("vcan0", "20000004#0010000000000000")
        st = wait_for(lambda: (s := active.status())["bus"]["state"] == "PASSIVE" and s, 10 * SLOW, "passive")
        assert st["frames"]["error_frames"] >= 1
        assert st["trip"] is None and st["lifecycle"] == "active", (st["trip"], st["events"][-3:])
        cansend("vcan0", "20000040#0000000000000000")  # CAN_ERR_BUSOFF
        st = wait_for(partial(tripped, active), 10.0 * SLOW, "bus-off trip", (active.proc,))
        assert st["trip"] == "BUS_OFF" and st["bus"]["state"] == "ERROR", (st["trip"], st["bus"])
        assert st["lifecycle"] == "inactive"
        with active.client() as c, pytest.raises(ApiError):
            c.clear()
    finally:
        cansend("vcan0", "20000100#0000000000000000")  # CAN_ERR_RESTARTED
    wait_for(lambda: active.status()["bus"]["state"] == "ACTIVE", 10.0 * SLOW, "restarted")
    with active.client() as c:
        c.clear()
    enable(active)


@contextlib.contextmanager
def link_down(channel: str) -> Iterator[None]:
    ip_link(channel, "down")
    try:
        yield
    finally:
        ip_link(channel, "up")


def test_link_down_trips_to_safe_state_and_recovers(bench: Bench, active: DaemonProc, tmp_path: Path) -> None:
    """`ip link set vcan0 down` while torque is commanded: BUS_ERROR trip and safe state; the
    simulated drive, cut off, faults on its watchdog. Up again: the commands on the bus are
    Enable=0 with zero torque, clearing succeeds, and the actuator enables again."""
    need_tools("candump", "ip")
    assert bench.sim is not None
    sim_log = len(bench.sim.log_text())
    with link_down("vcan0"):
        st = wait_for(partial(tripped, active), 10.0 * SLOW, "trip on link down", (active.proc,))
        assert st["trip"] == "BUS_ERROR", (st["trip"], st["trip_detail"])
        assert st["lifecycle"] == "inactive" and st["bus"]["error"], st["bus"]
        wait_for(lambda: "FAULT WATCHDOG" in bench.sim.log_text()[sim_log:], 10.0 * SLOW, "drive watchdog")
    with candump("vcan0", tmp_path / "up.log", "102:7FF") as frames:
        time.sleep(0.3 * SLOW)
    codec = load_codec()
    cmds = [codec.decode(f.can_id, f.data) for f in frames]
    assert cmds, "no DRIVE_CMD after the link came back"
    assert all(isinstance(c, DriveCmd) and c.enable == 0 and c.torque_cmd == 0.0 for c in cmds), cmds
    with active.client() as c:
        c.clear()
        wait_for(lambda: c.status()["drive_state"] == "DISABLED", 10.0 * SLOW, "drive cleared")
    enable(active)
