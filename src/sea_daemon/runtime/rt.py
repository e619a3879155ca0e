"""Real-time set-up of the loop thread: each step tried, and what happened reported.

SCHED_FIFO, CPU affinity, mlockall, timer slack, a frozen, disabled garbage collector, a
CPU-latency (PM QoS) request that keeps idle CPUs out of slow idle states, and where the kernel
cannot honour that request, an idle poller. Where a step is not permitted the daemon warns and
goes on soft-real-time (stalls of 7 to 75 ms happen on these VMs whatever the scheduling).

The PM QoS request is the one step that is not the thread's: it holds for the whole machine while
its file stays open, so the report owns it and `RealtimeReport.release()` (or the process's end,
SIGKILL included: the kernel drops a request with its file) gives it back. On these VMs an idle
vCPU halts and the host runs others on its core: a 1 kHz cycle that wakes from a halt found cold
caches and took 81 us p50; with the request at 0 us (idle CPUs poll) the same cycle took 42 us.

Only a cpuidle driver reads that request. A kernel without one (`/sys/devices/system/cpu/cpuidle/
current_driver` says "none", as on the VMs of 2026-12-18) halts an idle CPU whatever is asked;
there `idle_poll` starts a SCHED_IDLE busy loop pinned to the loop's CPU (a process of its own:
it never holds the loop's GIL, and any other task takes the CPU from it at once), which keeps
that vCPU awake. Measured with the loop in its own process, 3 s windows: work p50 58-67 us,
p99 84-115 us with it; 57-98 us and 125-173 us without.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from sea_daemon.config import RealtimeConfig

log = logging.getLogger(__name__)

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
#: The kernel's CPU-latency PM QoS interface: write an int32 [us], keep the file open.
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
#: Which cpuidle driver the kernel runs ("none": idle CPUs halt, PM QoS requests are not read).
CPUIDLE_DRIVER = "/sys/devices/system/cpu/cpuidle/current_driver"
PR_SET_PDEATHSIG = 1
#: The idle poller, run as `python -I -S -c IDLE_POLLER PARENT_PID CPU`: it dies with the thread
#: that started it (PDEATHSIG), runs only where nothing else wants the CPU, and spins.
IDLE_POLLER = """\
import ctypes, os, signal, sys
ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)
if os.getppid() != int(sys.argv[1]):
    sys.exit(0)
os.sched_setaffinity(0, {int(sys.argv[2])})
os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
while True:
    pass
"""


@dataclass(slots=True)
class RealtimeReport:
    """What each real-time step did: 'ok', 'off' or the reason it failed."""

    steps: dict[str, str] = field(default_factory=dict)
    #: The open /dev/cpu_dma_latency whose request holds while it is open (None: none held).
    latency_fd: int | None = None
    #: The idle poller keeping the loop's CPU awake (None: none running).
    idle_poller: subprocess.Popen[bytes] | None = None

    @property
    def hard(self) -> bool:
        """True when SCHED_FIFO and mlockall both took effect."""
        return self.steps.get("sched_fifo") == "ok" and self.steps.get("mlockall") == "ok"

    def summary(self) -> str:
        """One line for the log."""
        return ", ".join(f"{k}={v}" for k, v in self.steps.items())

    def release(self) -> None:
        """Give back the CPU-latency request and stop the idle poller (idle CPUs may halt
        again); idempotent."""
        fd, self.latency_fd = self.latency_fd, None
        if fd is not None:
            os.close(fd)
        poller, self.idle_poller = self.idle_poller, None
        if poller is not None:
            poller.kill()
            poller.wait()


def cpuidle_driver(path: str = CPUIDLE_DRIVER) -> str:
    """The kernel's cpuidle driver; "none" when it has none (or says nothing)."""
    try:
        return Path(path).read_text().strip() or "none"
    except OSError:
        return "none"


def wants_idle_poll(cfg: RealtimeConfig, driver: str | None = None) -> bool:
    """Whether to run the idle poller: asked for, or (auto) the CPU-latency request is 0 for a
    real-time loop and no cpuidle driver is there to honour it."""
    if cfg.idle_poll != "auto":
        return cfg.idle_poll == "on"
    if cfg.sched_fifo_priority <= 0 or cfg.cpu_dma_latency_us != 0:
        return False
    return (driver if driver is not None else cpuidle_driver()) == "none"


def start_idle_poller(cpu: int) -> tuple[subprocess.Popen[bytes] | None, str]:
    """A SCHED_IDLE busy loop pinned to `cpu` (see the module docstring): the process, or None
    and why it could not start."""
    try:
        proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", IDLE_POLLER, str(os.getpid()), str(cpu)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            close_fds=True,
        )
    except OSError as exc:
        return None, f"idle poller: {exc.strerror}"
    return proc, f"cpu {cpu} (pid {proc.pid})"


def hold_cpu_latency(us: int, path: str = CPU_DMA_LATENCY) -> tuple[int | None, str]:
    """Ask the kernel that no idle CPU take longer than `us` [us] to wake (a PM QoS request).

    Returns the open file that holds the request and 'ok', or None and why it failed (no such
    device off Linux or in a container, EACCES without root)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return None, f"{path}: {exc.strerror}"
    try:
        os.write(fd, struct.pack("=i", us))
    except OSError as exc:
        os.close(fd)
        return None, f"{path}: {exc.strerror}"
    return fd, "ok"


def effective_cpu_latency_us(path: str = CPU_DMA_LATENCY) -> int:
    """The machine's current CPU-latency bound [us]: the tightest request held by anyone."""
    with open(path, "rb") as f:
        return int(struct.unpack("=i", f.read(4))[0])


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


def set_timer_slack(ns: int, libc: ctypes.CDLL | None = None) -> str:
    """Timer slack of the calling thread [ns]: its sleeps wake this close to their deadline
    even under SCHED_OTHER (the kernel's default is 50 us). "ok" or the error."""
    libc = libc or _libc()
    if libc is None:
        return "no libc"
    rc = libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)
    return "ok" if rc == 0 else os.strerror(ctypes.get_errno())


def apply_realtime(cfg: RealtimeConfig, thread_level: bool = True) -> RealtimeReport:
    """Apply the real-time settings to the calling thread (and process for mlockall)."""
    report = RealtimeReport()
    steps = report.steps
    libc = _libc()
    if libc is not None and cfg.timer_slack_ns > 0:
        steps["timer_slack"] = set_timer_slack(cfg.timer_slack_ns, libc)
    poll = wants_idle_poll(cfg)
    cpus = set(cfg.cpu_affinity)
    if poll and len(cpus) != 1:
        # the poller keeps one CPU awake: the loop runs there (the last CPU it may use)
        cpus = {max(cpus or os.sched_getaffinity(0))}
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            steps["affinity"] = "ok" if cfg.cpu_affinity else f"cpu {min(cpus)} (idle poller's)"
        except (OSError, ValueError) as exc:
            steps["affinity"] = str(exc)
            poll = False
    else:
        steps["affinity"] = "off"
    if poll:  # before mlockall and SCHED_FIFO: the poller inherits neither
        report.idle_poller, steps["idle_poll"] = start_idle_poller(min(cpus))
    else:
        steps["idle_poll"] = "off"
    if cfg.mlockall:
        if libc is None:
            steps["mlockall"] = "no libc"
        else:
            rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
            steps["mlockall"] = "ok" if rc == 0 else os.strerror(ctypes.get_errno())
    else:
        steps["mlockall"] = "off"
    if cfg.sched_fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sched_fifo_priority))
            steps["sched_fifo"] = "ok"
        except (OSError, AttributeError) as exc:
            steps["sched_fifo"] = str(exc)
    else:
        steps["sched_fifo"] = "off"
    if cfg.gc_freeze:
        gc.collect()
        gc.freeze()
        steps["gc_freeze"] = "ok"
    if cfg.cpu_dma_latency_us >= 0:
        report.latency_fd, steps["cpu_dma_latency"] = hold_cpu_latency(cfg.cpu_dma_latency_us)
    else:
        steps["cpu_dma_latency"] = "off"
    # a thread that wants the GIL waits at most this long for a busy one to yield it
    sys.setswitchinterval(2e-4)
    steps["switch_interval"] = "200us"
    failed = [k for k, v in steps.items() if v not in ("ok", "off", "200us") and not v.startswith("cpu ")]
    if failed:
        log.warning("real-time set-up incomplete (%s): running soft real-time", report.summary())
    else:
        log.info("real-time set-up: %s", report.summary())
    return report


def reset_scheduler() -> None:
    """Back to SCHED_OTHER (used by tests and benchmarks that apply real-time settings)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):  # pragma: no cover
        pass
