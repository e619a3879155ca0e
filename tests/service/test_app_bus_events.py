"""The daemon process (in-process, built-in simulator on a virtual bus) reacting to bus events.

A peer on the same virtual channel plays an external node: an error frame reporting bus-off
must trip BUS_OFF and block clearing until a restart is reported (PROTOCOL.md section 11); an
ESTOP with the wrong DLC must be counted as malformed and still trip, and the simulated drive
must fail safe on it (section 9). The same is tested over a real kernel in tests/socketcan.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from sea_daemon.canbus import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED
from sea_daemon.client import Client
from sea_daemon.config import load_config
from sea_daemon.errors import ApiError
from sea_daemon.paths import DEFAULT_CONFIG
from sea_daemon.service.app import Daemon


def wait(cond: Callable[[], Any], timeout: float = 5.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Client, can.BusABC]]:
    cfg = load_config(
        DEFAULT_CONFIG,
        {
            "loop.rate_hz": 200.0,
            "control.kp": 0.1,
            "control.kd": 0.005,
            "loop.realtime.sched_fifo_priority": 0,
            "loop.realtime.mlockall": False,
            "loop.realtime.spin_us": 0.0,
            # this machine stalls 7 to 75 ms now and then: these tests are about bus events
            "limits.sample_age_max": 0.25,
            "limits.stuck_counter_cycles": 50,
            "limits.overrun_consecutive_max": 1000,
            "drive.watchdog_ms": 200,
        },
    )
    channel = f"sea-bus-events-{os.getpid()}"
    sock = tmp_path_factory.mktemp("bus-events") / "api.sock"
    # a loop thread: python-can's virtual bus (the peer below) reaches only its own process
    daemon = Daemon(cfg, "virtual", channel, sim=True, socket_path=str(sock), loop_process=False)
    peer = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    daemon.start()
    try:
        with Client(str(sock)) as client:
            yield client, peer
    finally:
        daemon.stop()
        peer.shutdown()


def enable(c: Client) -> None:
    c.enable()
    wait(lambda: c.status()["lifecycle"] == "active")
    c.set_torque(1.0, 30.0)


def reset(c: Client) -> None:
    c.disable()
    c.clear()
    wait(lambda: (s := c.status())["drive_state"] == "DISABLED" and s["trip"] is None)


def test_bus_off_error_frame_trips_and_blocks_clear_until_restart(bench: tuple[Client, can.BusABC]) -> None:
    c, peer = bench
    enable(c)
    peer.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, data=bytes(8), is_error_frame=True))
    st = wait(lambda: (s := c.status())["trip"] and s)
    assert st["trip"] == "BUS_OFF" and st["bus"]["state"] == "ERROR" and st["lifecycle"] == "inactive"
    assert st["frames"]["error_frames"] >= 1
    with pytest.raises(ApiError, match="BUS_OFF"):
        c.clear()
    peer.send(can.Message(arbitration_id=CAN_ERR_RESTARTED, data=bytes(8), is_error_frame=True))
    wait(lambda: c.status()["bus"]["state"] == "ACTIVE")
    reset(c)
    enable(c)
    c.disable()


def test_estop_with_wrong_dlc_is_malformed_and_still_stops(bench: tuple[Client, can.BusABC]) -> None:
    c, peer = bench
    reset(c)
    enable(c)
    before = c.status()["frames"]["bad_length"]
    peer.send(can.Message(arbitration_id=0x001, data=b"\x09", is_extended_id=False))
    st = wait(lambda: (s := c.status())["trip"] and s["drive_state"] == "FAULT" and s)
    assert st["trip"] == "ESTOP" and st["drive_fault"] == 7  # the drive: FAULT ESTOP
    assert st["frames"]["bad_length"] == before + 1
    reset(c)
