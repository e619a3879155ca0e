"""The real-time set-up's CPU-latency (PM QoS) request: held while its file is open, reported,
given back by `release()`."""

from __future__ import annotations

import os
import struct
import sys
from pathlib import Path

import pytest

from sea_daemon.config import RealtimeConfig
from sea_daemon.runtime.rt import (
    CPU_DMA_LATENCY,
    apply_realtime,
    effective_cpu_latency_us,
    hold_cpu_latency,
)

#: A set-up that touches nothing but the CPU-latency request (and the switch interval).
QUIET = {"sched_fifo_priority": 0, "mlockall": False, "gc_freeze": False}


@pytest.fixture(autouse=True)
def _keep_switch_interval():
    before = sys.getswitchinterval()
    yield
    sys.setswitchinterval(before)


def test_hold_writes_the_request_as_int32_and_keeps_the_file_open(tmp_path: Path) -> None:
    target = tmp_path / "latency"
    target.write_bytes(b"")
    fd, why = hold_cpu_latency(7, str(target))
    assert why == "ok" and fd is not None
    try:
        os.fstat(fd)  # still open: the kernel's request lives as long as the file
        assert target.read_bytes() == struct.pack("=i", 7)
    finally:
        os.close(fd)


def test_hold_on_a_missing_device_says_which_and_holds_nothing(tmp_path: Path) -> None:
    fd, why = hold_cpu_latency(0, str(tmp_path / "no-such-device"))
    assert fd is None
    assert "no-such-device" in why and "No such file" in why


def test_off_is_reported_and_holds_nothing() -> None:
    report = apply_realtime(RealtimeConfig(**QUIET, cpu_dma_latency_us=-1))
    assert report.steps["cpu_dma_latency"] == "off"
    assert report.latency_fd is None
    report.release()  # nothing to give back: no error


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.W_OK), reason=f"{CPU_DMA_LATENCY} not writable")
def test_the_kernel_holds_the_request_until_release() -> None:
    before = effective_cpu_latency_us()
    report = apply_realtime(RealtimeConfig(**QUIET, cpu_dma_latency_us=0))
    try:
        assert report.steps["cpu_dma_latency"] == "ok"
        assert report.latency_fd is not None
        assert effective_cpu_latency_us() == 0
    finally:
        report.release()
    assert report.latency_fd is None
    assert effective_cpu_latency_us() == before
    report.release()  # idempotent
