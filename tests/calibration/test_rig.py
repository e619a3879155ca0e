"""The real-time rig: the daemon's loop on a python-can bus, here against the real-time simulator."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest
from calib_helpers import SIM_CONFIG, SOFT_RT

from sea_daemon.calibration.rig import CalibrationAbort, DaemonRig
from sea_daemon.calibration.routine import Plan, calibration_config, tare_profile
from sea_daemon.config import load_config
from sea_daemon.devices.actuator import Lifecycle


def _rig(tmp_path: Path) -> DaemonRig:
    cfg = calibration_config(load_config(SIM_CONFIG, SOFT_RT))
    channel = f"sea-cal-rig-{os.getpid()}-{tmp_path.name}"
    return DaemonRig(cfg, "virtual", channel, socket_path=str(tmp_path / "api.sock"), sim=True)


def test_daemon_rig_enables_runs_a_profile_and_stops(tmp_path: Path) -> None:
    for attempt in (1, 2):
        try:
            _run_once(tmp_path / f"try{attempt}")
            return
        except CalibrationAbort as exc:
            # a shared 2-vCPU machine can stall this process for longer than any watchdog: retry once
            if attempt == 2 or not any(
                w in exc.reason for w in ("STALE", "DRIVE_FAULT", "STUCK", "left ACTIVE")
            ):
                raise


def _run_once(tmp_path: Path) -> None:
    tmp_path.mkdir()
    rig = _rig(tmp_path)
    try:
        rig.start()
        assert rig.engine.actuator.state is Lifecycle.ACTIVE
        assert set(rig.versions()) == {"drive", "spring", "tsensor"}
        cols = rig.run(tare_profile(Plan(tare_s=0.3)))
        on = cols["profile_cycle"] >= 0
        assert 0.25 * 500 < np.count_nonzero(on) <= 0.3 * 500 + 1
        assert np.all(cols["tau_cmd"][on] == 0.0)  # open loop at zero torque: exactly zero
        assert np.all(np.isfinite(cols["tau_sensor"][on]))
        rig.safe_stop()
        assert rig.engine.actuator.state is Lifecycle.INACTIVE
    finally:
        rig.close()


def test_daemon_rig_refuses_while_a_daemon_serves_the_socket(tmp_path: Path) -> None:
    rig = _rig(tmp_path)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(str(tmp_path / "api.sock"))
        server.listen(1)
        with pytest.raises(CalibrationAbort, match="a daemon is running"):
            rig.start()
    assert rig.daemon.link is None  # refused before the loop opened the bus: no second host on it
    rig.close()
