"""The real-time set-up's CPU-latency (PM QoS) request: held while its file is open, reported,
given back by `release()`; the idle poller that stands in for it where no cpuidle driver reads
it: when it runs, where, at what priority, and that it never outlives the loop."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sea_daemon.config import RealtimeConfig
from sea_daemon.runtime.rt import (
    CPU_DMA_LATENCY,
    apply_realtime,
    cpuidle_driver,
    effective_cpu_latency_us,
    hold_cpu_latency,
    start_idle_poller,
    wants_idle_poll,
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


def _alive(pid: int) -> bool:
    """True while `pid` runs (a zombie counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _gone_within(pid: int, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not _alive(pid):
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize(
    ("changes", "driver", "expected"),
    [
        ({}, "none", True),  # these VMs: the request is not read, the poller stands in
        ({}, "haltpoll", False),  # a cpuidle driver honours the request itself
        ({"cpu_dma_latency_us": -1}, "none", False),  # no request: idle CPUs may halt
        ({"cpu_dma_latency_us": 20}, "none", False),  # a shallow idle state is allowed
        ({"sched_fifo_priority": 0}, "none", False),  # no real-time loop to keep warm
        ({"idle_poll": "on", "cpu_dma_latency_us": -1}, "haltpoll", True),
        ({"idle_poll": "off"}, "none", False),
    ],
)
def test_idle_poll_runs_where_the_latency_request_cannot_keep_the_cpu_awake(
    changes: dict[str, object], driver: str, expected: bool
) -> None:
    cfg = RealtimeConfig(**{"cpu_dma_latency_us": 0, **changes})  # type: ignore[arg-type]
    assert wants_idle_poll(cfg, driver) is expected


def test_cpuidle_driver_is_none_when_the_kernel_says_nothing(tmp_path: Path) -> None:
    assert cpuidle_driver(str(tmp_path / "missing")) == "none"
    (tmp_path / "driver").write_text("haltpoll\n")
    assert cpuidle_driver(str(tmp_path / "driver")) == "haltpoll"


def test_the_idle_poller_spins_at_idle_priority_on_its_cpu_until_released() -> None:
    cpu = max(os.sched_getaffinity(0))
    proc, why = start_idle_poller(cpu)
    assert proc is not None, why
    try:
        assert why == f"cpu {cpu} (pid {proc.pid})"
        end = time.monotonic() + 10.0
        while os.sched_getscheduler(proc.pid) != os.SCHED_IDLE and time.monotonic() < end:
            time.sleep(0.02)  # it sets its own policy and CPU once its interpreter is up
        assert os.sched_getscheduler(proc.pid) == os.SCHED_IDLE
        assert os.sched_getaffinity(proc.pid) == {cpu}
        assert proc.poll() is None
    finally:
        proc.kill()
        proc.wait()


def test_the_idle_poller_dies_with_the_loop_even_killed() -> None:
    """A loop process killed with SIGKILL runs no clean-up: PDEATHSIG ends its poller."""
    starter = (
        "import sys, time\n"
        "from sea_daemon.runtime.rt import start_idle_poller\n"
        "proc, why = start_idle_poller(0)\n"
        "print(proc.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    loop = subprocess.Popen([sys.executable, "-c", starter], stdout=subprocess.PIPE, text=True)
    try:
        assert loop.stdout is not None
        poller = int(loop.stdout.readline())
        assert _alive(poller)
        loop.send_signal(signal.SIGKILL)
        loop.wait()
        assert _gone_within(poller, 10.0), "the idle poller outlived the process that started it"
    finally:
        loop.kill()
        loop.wait()


def test_apply_realtime_pins_the_loop_beside_its_poller_and_release_stops_it() -> None:
    seen: dict[str, object] = {}

    def loop_thread() -> None:  # a thread of its own: the affinity is the thread's
        report = apply_realtime(RealtimeConfig(**QUIET, cpu_dma_latency_us=-1, idle_poll="on"))
        try:
            seen["steps"] = dict(report.steps)
            seen["affinity"] = os.sched_getaffinity(0)
            assert report.idle_poller is not None
            seen["pid"] = report.idle_poller.pid
        finally:
            report.release()
            report.release()  # idempotent

    t = threading.Thread(target=loop_thread)
    t.start()
    t.join(30.0)
    cpu = max(os.sched_getaffinity(0))
    steps = seen["steps"]
    assert isinstance(steps, dict)
    assert seen["affinity"] == {cpu}
    assert steps["affinity"] == f"cpu {cpu} (idle poller's)"
    assert steps["idle_poll"] == f"cpu {cpu} (pid {seen['pid']})"
    assert not _alive(int(seen["pid"]))  # type: ignore[call-overload]
