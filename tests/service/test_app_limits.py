"""The daemon with its built-in simulator runs with the simulator mode's timing limits and says so:
in the log at start, in `status.limits_in_force` (each widened key, its value and why) and in the
limits status reports; the physical limits stay the config's."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from sea_daemon.client import Client
from sea_daemon.config import load_config
from sea_daemon.runtime.host import TIMING_KEYS
from sea_daemon.service.app import Daemon

#: The loop as a thread of this test (no real-time set-up in pytest's process): SCHED_OTHER, so
#: the host is not real-time capable on any machine and the widening is certain.
THREAD_LOOP = {
    "loop.realtime.sched_fifo_priority": 0,
    "loop.realtime.mlockall": False,
    "loop.realtime.cpu_dma_latency_us": -1,
    "loop.realtime.idle_poll": "off",
    "loop.realtime.stall_probe_s": 0.3,
}


def test_sim_daemon_reports_the_limits_in_force(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cfg = load_config(overrides=THREAD_LOOP)
    sock = str(tmp_path / "s")
    daemon = Daemon(
        cfg, "loopback", f"sea-limits-{os.getpid()}", sim=True, socket_path=sock, loop_process=False
    )
    with caplog.at_level(logging.INFO, logger="sea_daemon"):
        daemon.start()
    try:
        with Client(sock) as c:
            st = c.status()
    finally:
        daemon.stop()
    lif = st["limits_in_force"]
    assert lif["mode"] == "simulator" and not lif["real_time_capable"]
    assert any("SCHED_OTHER" in why for why in lif["not_real_time"])
    assert lif["host"]["probe_s"] > 0 and lif["host"]["cpus"]  # measured at start
    assert set(lif["widened"]) == set(TIMING_KEYS)
    for key, row in lif["widened"].items():
        assert row["value"] > row["config"] and row["unit"] and row["why"], key
    # what status reports as the limits is what the loop runs with
    age = lif["widened"]["limits.sample_age_max"]["value"]
    assert st["limits"]["sample_age_max"] == age > cfg.limits.sample_age_max
    assert st["limits"]["torque_max"] == cfg.limits.torque_max
    assert st["limits"]["deflection_max"] == cfg.limits.deflection_max
    lines = [r.getMessage() for r in caplog.records]
    assert any(
        line.startswith("limits in force: simulator mode") and "sample_age_max" in line for line in lines
    )
