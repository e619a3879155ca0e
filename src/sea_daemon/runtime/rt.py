"""Real-time set-up of the loop thread: each step tried, and what happened reported.

SCHED_FIFO, CPU affinity, mlockall, timer slack and a frozen, disabled garbage collector. Where
a step is not permitted the daemon warns and goes on soft-real-time (see MACHINE-NOTES: stalls
of 7 to 75 ms happen here whatever the scheduling).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import sys
from dataclasses import dataclass, field

from sea_daemon.config import RealtimeConfig

log = logging.getLogger(__name__)

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29


@dataclass(slots=True)
class RealtimeReport:
    """What each real-time step did: 'ok', 'off' or the reason it failed."""

    steps: dict[str, str] = field(default_factory=dict)

    @property
    def hard(self) -> bool:
        """True when SCHED_FIFO and mlockall both took effect."""
        return self.steps.get("sched_fifo") == "ok" and self.steps.get("mlockall") == "ok"

    def summary(self) -> str:
        """One line for the log."""
        return ", ".join(f"{k}={v}" for k, v in self.steps.items())


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


def apply_realtime(cfg: RealtimeConfig, thread_level: bool = True) -> RealtimeReport:
    """Apply the real-time settings to the calling thread (and process for mlockall)."""
    report = RealtimeReport()
    steps = report.steps
    libc = _libc()
    # timer slack: makes sleeps wake close to their deadline even under SCHED_OTHER
    if libc is not None and cfg.timer_slack_ns > 0:
        rc = libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(cfg.timer_slack_ns), 0, 0, 0)
        steps["timer_slack"] = "ok" if rc == 0 else os.strerror(ctypes.get_errno())
    if cfg.cpu_affinity:
        try:
            os.sched_setaffinity(0, set(cfg.cpu_affinity))
            steps["affinity"] = "ok"
        except (OSError, ValueError) as exc:
            steps["affinity"] = str(exc)
    else:
        steps["affinity"] = "off"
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
    # a thread that wants the GIL waits at most this long for a busy one to yield it
    sys.setswitchinterval(2e-4)
    steps["switch_interval"] = "200us"
    failed = [k for k, v in steps.items() if v not in ("ok", "off", "200us")]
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
