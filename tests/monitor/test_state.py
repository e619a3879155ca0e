"""The dashboard's bookkeeping: frame rates and bus load from counters, telemetry windows."""

from __future__ import annotations

import math
from typing import Any

import pytest

from sea_daemon.monitor.state import TELEMETRY_FIELDS, WORST_FRAME_BITS, MonitorState


def _status(t: float, drive: int, spring: int, sent: int) -> dict[str, Any]:
    return {
        "time": t,
        "frames": {"total": drive + spring, "error_frames": 0, "per_node": {"2": drive, "3": spring}},
        "bus": {"sent": sent, "bitrate": 1_000_000, "node_ids": {"drive": 2, "spring": 3, "tsensor": 4}},
    }


def test_frame_rates_and_bus_load_come_from_counter_differences() -> None:
    s = MonitorState("/x")
    for k in range(21):  # 2 s of status at 10 Hz: drive 1100/s, spring 1000/s, host 2000/s
        t = 100.0 + 0.1 * k
        s.on_status(_status(t, 110 * k, 100 * k, 200 * k))
    assert s.rates["drive"] == pytest.approx(1100.0)
    assert s.rates["spring"] == pytest.approx(1000.0)
    assert s.rates["tsensor"] == 0.0  # configured but silent
    assert s.rates["host_tx"] == pytest.approx(2000.0)
    assert s.bus_load == pytest.approx((2100.0 + 2000.0) * WORST_FRAME_BITS / 1e6)


def test_a_daemon_restart_resets_the_rates() -> None:
    s = MonitorState("/x")
    for k in range(15):
        s.on_status(_status(50.0 + 0.1 * k, 100 * k, 100 * k, 100 * k))
    s.on_status(_status(1.0, 5, 5, 5))  # time went back: counters of a new daemon
    s.on_status(_status(1.5, 505, 505, 505))
    assert s.rates["drive"] == pytest.approx(1000.0)


def test_telemetry_window_is_bounded_and_null_is_nan() -> None:
    s = MonitorState("/x", window_s=1.0, telemetry_hz=50.0)
    i_ref = TELEMETRY_FIELDS.index("tau_ref")
    i_sensor = TELEMETRY_FIELDS.index("tau_sensor")
    for k in range(120):
        row: list[Any] = [0.0] * len(TELEMETRY_FIELDS)
        row[0], row[i_ref], row[i_sensor] = 0.02 * k, float(k), None
        s.on_telemetry({"telemetry": [row], "dropped": 3})
    assert len(s.history["tau_ref"]) == 50  # 1 s at 50 Hz
    assert s.history["tau_ref"][-1] == 119.0
    assert math.isnan(s.latest["tau_sensor"])
    assert s.dropped == 3


def test_connection_state_counts_attempts_and_keeps_the_outage_start() -> None:
    s = MonitorState("/x")
    s.on_disconnected("no daemon", wall=10.0)
    s.on_disconnected("no daemon", wall=11.0)
    assert (s.connected, s.attempts, s.down_since) == (False, 2, 10.0)
    s.on_connected()
    assert s.connected and s.attempts == 0
    s.on_disconnected("connection lost", wall=20.0)
    s.on_disconnected("no daemon", wall=21.0)
    assert s.down_since == 20.0 and s.status is None
    assert (s.down_reason, s.last_attempt) == ("connection lost", "no daemon")
