"""The daemon's real-time set-up is reported at start and its machine-wide part, the CPU-latency
request, is given back at stop (idle CPUs must not keep polling after the daemon is gone)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sea_daemon.config import SHARED_MACHINE_OVERRIDES, load_config
from sea_daemon.paths import DEFAULT_CONFIG
from sea_daemon.runtime.rt import CPU_DMA_LATENCY, effective_cpu_latency_us
from sea_daemon.service.app import Daemon


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.W_OK), reason=f"{CPU_DMA_LATENCY} not writable")
def test_daemon_holds_the_cpu_latency_request_while_running(tmp_path: Path) -> None:
    before = effective_cpu_latency_us()
    overrides = {**SHARED_MACHINE_OVERRIDES, "loop.realtime.cpu_dma_latency_us": 0}
    cfg = load_config(DEFAULT_CONFIG, overrides)
    daemon = Daemon(
        cfg, "loopback", f"sea-rt-{os.getpid()}", sim=True, socket_path=str(tmp_path / "s"), loop_process=True
    )
    daemon.start()
    try:
        assert daemon.link is not None
        steps = daemon.link.info["realtime"]  # the loop process reports its set-up when ready
        assert steps["cpu_dma_latency"] == "ok"
        assert effective_cpu_latency_us() == 0  # held by the loop process
    finally:
        daemon.stop()
    assert effective_cpu_latency_us() == before  # given back when the loop process ended
