"""Real-time loop figures: work per cycle, lateness and misses against a bare loop, the highest
rate, the API's effect on the loop (GIL) and the API's own round trips.

"Daemon" is the real thing as `sea daemon --sim` runs it: `service.app.Daemon` with its
`Engine` cycle (drain, decode, law + safety, encode, send) in `runtime.loop.FixedRateLoop` on
the real-time thread (SCHED_FIFO, mlockall, timer slack, gc frozen, sleep-then-spin), over a
python-can `virtual` bus, with the simulated SEA on the other side of that bus in a thread of
the SAME process (`sim.runner.run_realtime`): the simulator shares the GIL with the loop, so its
work can delay the loop. "Bare" is the same `FixedRateLoop` with the same real-time set-up and
wake-up, an empty cycle and no other thread: what this machine gives any Python loop. Blocks of
both are interleaved in one run so that load from other processes hits both alike.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sea_daemon.bench.common import Mode, dist_us
from sea_daemon.config import Config, RealtimeConfig
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.runtime.clock import MonotonicClock
from sea_daemon.runtime.loop import FixedRateLoop, LoopStats
from sea_daemon.runtime.rt import apply_realtime
from sea_daemon.service.app import Daemon

log = logging.getLogger(__name__)

SIM_PLACEMENT = (
    "simulated SEA in a thread of the daemon's process (sim.runner.run_realtime on the in-process "
    "loopback bus, SCHED_FIFO one below the loop when permitted): it shares the GIL with the loop"
)
_names = itertools.count()
#: Fraction of missed cycles under which a rate counts as sustained.
MAX_MISS_RATE = 0.01
ENABLE_ATTEMPTS = 5


@dataclass
class Block:
    """One measured stretch of a loop: per-cycle lateness and work [s] and the counters."""

    kind: str
    rate_hz: float
    seconds: float
    lateness: np.ndarray[Any, Any]
    work: np.ndarray[Any, Any]
    cycles: int
    missed: int
    overruns: int
    trips: list[str] = field(default_factory=list)
    active: bool = True  # the actuator was enabled at the end of the block

    @property
    def due(self) -> int:
        """Deadlines that fell in the block (run or skipped)."""
        return self.cycles + self.missed


@dataclass(frozen=True)
class _Mark:
    cycles: int
    missed: int
    overruns: int


def _mark(stats: LoopStats) -> _Mark:
    return _Mark(stats.cycles, stats.missed, stats.overruns)


def _window(stats: LoopStats, mark: _Mark, kind: str, rate: float, seconds: float) -> Block:
    """The cycles recorded since `mark` (the ring's newest `size` at most), copied out."""
    end_cycles, end_index = stats.cycles, stats.index
    n = min(end_cycles - mark.cycles, stats.size)
    idx = np.arange(end_index - n, end_index) % stats.size
    lat = np.frombuffer(stats.lateness, dtype=np.float64)[idx].copy()
    work = np.frombuffer(stats.work, dtype=np.float64)[idx].copy()
    return Block(
        kind,
        rate,
        seconds,
        lat,
        work,
        end_cycles - mark.cycles,
        stats.missed - mark.missed,
        stats.overruns - mark.overruns,
    )


def bare_block(rate: float, seconds: float, rt: RealtimeConfig, warmup: float = 0.2) -> Block:
    """`FixedRateLoop` with an empty cycle on a thread with the daemon's real-time set-up."""
    stats = LoopStats()
    loop = FixedRateLoop(
        lambda now, period: None, rate, MonotonicClock(), spin_s=rt.spin_us * 1e-6, stats=stats
    )
    stop = threading.Event()

    def run() -> None:
        apply_realtime(rt)
        loop.run(stop)

    thread = threading.Thread(target=run, name="bench-bare-loop", daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 10.0
        while stats.cycles == 0 and time.monotonic() < deadline:  # real-time set-up (mlockall) first
            time.sleep(0.01)
        time.sleep(warmup)
        mark = _mark(stats)
        time.sleep(seconds)
        return _window(stats, mark, "bare", rate, seconds)
    finally:
        stop.set()
        thread.join(timeout=2.0)


def ensure_active(daemon: Daemon, torque: float = 1.0) -> bool:
    """Enable the actuator (clearing a latched trip first) and hold `torque` [N m]; True if active.

    A machine stall (7 to 75 ms here) during the handshake or the warm-up trips SAMPLE_STALE:
    clear and retry. A machine too loaded to keep the samples fresh is measured anyway (the cycle
    still drains, decodes, runs law and supervisor, encodes and sends): the block says so."""
    engine = daemon.engine
    assert engine is not None
    if engine.actuator.state is Lifecycle.ACTIVE and engine.safety.latched is None:
        return True
    for attempt in range(ENABLE_ATTEMPTS):
        try:
            if engine.safety.latched is not None:
                time.sleep(0.1)
                engine.submit(engine.do_clear, timeout=2.0)
            engine.submit(engine.do_enable, timeout=2.0)
        except ValueError as exc:
            log.warning("benchmark daemon: enable attempt %d refused: %s", attempt + 1, exc)
            continue
        deadline = time.monotonic() + 1.0
        while engine.actuator.state is not Lifecycle.ACTIVE and time.monotonic() < deadline:
            time.sleep(0.01)
        if engine.actuator.state is Lifecycle.ACTIVE:
            engine.submit(engine.do_set_torque(torque, daemon.cfg.limits.command_hold_max), timeout=2.0)
            return True
    log.warning(
        "benchmark daemon did not enable in %d attempts (%s, trip %s): measuring it disabled",
        ENABLE_ATTEMPTS,
        engine.actuator.error or engine.actuator.state.value,
        engine.safety.latched,
    )
    return False


@contextmanager
def running_daemon(cfg: Config, rate: float, workdir: Path, torque: float = 1.0) -> Iterator[Daemon]:
    """A started `Daemon(sim=True)` at `rate`, actuator enabled and holding `torque` [N m]."""
    n = next(_names)
    daemon = Daemon(
        cfg,
        "loopback",  # as `sea daemon --sim` runs it
        f"sea-bench-{os.getpid()}-{n}",
        sim=True,
        socket_path=str(workdir / f"bench-{n}.sock"),
        rate_hz=rate,
    )
    try:
        daemon.start()
        ensure_active(daemon, torque)
        yield daemon
    finally:
        daemon.stop()


def _trips_since(daemon: Daemon, t0: float) -> list[str]:
    engine = daemon.engine
    assert engine is not None
    return [text for t, text in list(engine.events) if t >= t0 and "trip" in text]


def daemon_window(daemon: Daemon, seconds: float, warmup: float = 0.0) -> Block:
    """Measure a running daemon's loop for `seconds`."""
    loop, engine = daemon.loop, daemon.engine
    assert loop is not None and engine is not None
    time.sleep(warmup)
    ensure_active(daemon)  # re-enable after a trip during the warm-up or the previous window
    t0 = engine.now
    mark = _mark(loop.stats)
    time.sleep(seconds)
    block = _window(loop.stats, mark, "daemon", engine.rate_hz, seconds)
    block.trips = _trips_since(daemon, t0)
    block.active = engine.actuator.state is Lifecycle.ACTIVE
    return block


def daemon_block(cfg: Config, rate: float, seconds: float, workdir: Path, warmup: float = 0.5) -> Block:
    """Start a daemon at `rate`, measure `seconds` after `warmup`, stop it."""
    with running_daemon(cfg, rate, workdir) as daemon:
        return daemon_window(daemon, seconds, warmup)


def summarize(blocks: list[Block]) -> dict[str, Any]:
    """Pool blocks of one kind and rate: miss rate over all deadlines, lateness and work percentiles."""
    due = sum(b.due for b in blocks)
    missed = sum(b.missed for b in blocks)
    lat = np.concatenate([b.lateness for b in blocks]) if blocks else np.zeros(0)
    work = np.concatenate([b.work for b in blocks]) if blocks else np.zeros(0)
    out: dict[str, Any] = {
        "miss_rate": missed / due if due else math.nan,
        "missed": missed,
        "due": due,
        "overruns": sum(b.overruns for b in blocks),
        "lateness": dist_us(lat),
        "work": dist_us(work),
        "trips": [t for b in blocks for t in b.trips],
        "blocks_not_active": sum(1 for b in blocks if not b.active),
    }
    return out


# -- the API load processes ---------------------------------------------------------------------


class ApiLoad:
    """Client processes (`sea_daemon.bench.apiload`) driven over their stdin/stdout."""

    def __init__(self, n: int) -> None:
        env = dict(os.environ)
        src = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.procs = [
            subprocess.Popen(
                [sys.executable, "-m", "sea_daemon.bench.apiload"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                bufsize=1,
                env=env,
            )
            for _ in range(n)
        ]

    def send(self, line: str, which: list[int] | None = None) -> list[int]:
        """Send one command line to the given clients (default all); returns who got it."""
        ids = list(range(len(self.procs))) if which is None else which
        for i in ids:
            stdin = self.procs[i].stdin
            assert stdin is not None
            stdin.write(line + "\n")
            stdin.flush()
        return ids

    def replies(self, ids: list[int]) -> list[dict[str, Any]]:
        """One JSON answer from each client in `ids`; a client error raises."""
        out = []
        for i in ids:
            stdout = self.procs[i].stdout
            assert stdout is not None
            line = stdout.readline()
            if not line:
                raise RuntimeError(f"API load client {i} exited (code {self.procs[i].poll()})")
            reply: dict[str, Any] = json.loads(line)
            if "error" in reply:
                raise RuntimeError(f"API load client {i}: {reply['error']}")
            out.append(reply)
        return out

    def call(self, line: str, which: list[int] | None = None) -> list[dict[str, Any]]:
        """Send and wait for the answers."""
        return self.replies(self.send(line, which))

    def close(self) -> None:
        """Ask every client to quit; kill those that do not."""
        for p in self.procs:
            try:
                if p.stdin is not None:
                    p.stdin.write("quit\n")
                    p.stdin.close()
            except OSError:
                pass
        for p in self.procs:
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# -- the figures --------------------------------------------------------------------------------


def lateness_and_work(
    mode: Mode, cfg: Config, workdir: Path
) -> tuple[dict[str, Any], dict[str, Any], dict[tuple[str, float], list[Block]]]:
    """`loop_lateness` at 1 and 2 kHz (interleaved bare/daemon blocks) and `loop_work_1khz`."""
    rt = cfg.loop.realtime
    blocks: dict[tuple[str, float], list[Block]] = {}
    for _ in range(mode.blocks):
        for rate in (1000.0, 2000.0):
            blocks.setdefault(("bare", rate), []).append(bare_block(rate, mode.block_s, rt))
            blocks.setdefault(("daemon", rate), []).append(daemon_block(cfg, rate, mode.block_s, workdir))
    lateness: dict[str, Any] = {}
    for rate in (1000.0, 2000.0):
        d = summarize(blocks[("daemon", rate)])
        b = summarize(blocks[("bare", rate)])
        lateness[str(int(rate))] = {
            "miss_rate": d["miss_rate"],
            "bare_miss_rate": b["miss_rate"],
            "p99_us": d["lateness"]["p99_us"],
            "bare_p99_us": b["lateness"]["p99_us"],
            "p50_us": d["lateness"]["p50_us"],
            "bare_p50_us": b["lateness"]["p50_us"],
            "p999_us": d["lateness"]["p999_us"],
            "max_us": d["lateness"]["max_us"],
            "bare_max_us": b["lateness"]["max_us"],
            "bare_p999_us": b["lateness"]["p999_us"],
            "missed": d["missed"],
            "due": d["due"],
            "overruns": d["overruns"],
            "bare_missed": b["missed"],
            "bare_due": b["due"],
            "bare_overruns": b["overruns"],
            "work_p50_us": d["work"]["p50_us"],
            "work_p99_us": d["work"]["p99_us"],
            "trips": d["trips"],
            "blocks_not_active": d["blocks_not_active"],
        }
    w = summarize(blocks[("daemon", 1000.0)])["work"]
    work = {"p50_us": w["p50_us"], "p99_us": w["p99_us"], "p999_us": w["p999_us"], "max_us": w["max_us"]}
    work["sim"] = SIM_PLACEMENT
    lateness["sim"] = SIM_PLACEMENT
    lateness["blocks_per_rate"] = mode.blocks
    lateness["block_s"] = mode.block_s
    return lateness, work, blocks


def max_rate(
    mode: Mode, cfg: Config, workdir: Path, known: dict[tuple[str, float], list[Block]]
) -> dict[str, Any]:
    """Highest of `mode.search_rates` with under 1 % missed cycles, daemon and bare, ascending
    and stopping at a kind's first failure; 1 and 2 kHz reuse the lateness blocks."""
    rt = cfg.loop.realtime
    rates: dict[str, dict[str, float]] = {}
    ok = {"daemon": True, "bare": True}
    best = {"daemon": 0.0, "bare": 0.0}
    for rate in mode.search_rates:
        row: dict[str, float] = {}
        for kind in ("bare", "daemon"):
            if not ok[kind]:
                continue
            blocks = known.get((kind, float(rate)))
            if not blocks:
                if kind == "bare":
                    blocks = [bare_block(rate, mode.search_block_s, rt)]
                else:
                    blocks = [daemon_block(cfg, rate, mode.search_block_s, workdir)]
            miss = summarize(blocks)["miss_rate"]
            row[f"{kind}_miss_rate"] = miss
            if miss < MAX_MISS_RATE:
                best[kind] = float(rate)
            else:
                ok[kind] = False
        rates[str(int(rate))] = row
        if not ok["daemon"] and not ok["bare"]:
            break
    return {"hz": best["daemon"], "bare_hz": best["bare"], "rates": rates, "threshold": MAX_MISS_RATE}


def gil_and_api(
    mode: Mode, cfg: Config, workdir: Path, load: ApiLoad
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Loop lateness at 1 kHz with 0 clients vs N busy client processes (issue 5's GIL question)
    and the API's round trips and telemetry throughput, all against one daemon."""
    n = len(load.procs)
    windows: dict[str, list[Block]] = {}
    calls: dict[str, list[float]] = {}
    tel: list[dict[str, Any]] = []
    run_s = mode.gil_block_s + 0.6
    with running_daemon(cfg, 1000.0, workdir) as daemon:
        assert daemon.api is not None
        path = daemon.api.path
        time.sleep(0.3)
        api: dict[str, Any] = {}
        for op in ("status", "ping", "set_torque"):
            r = load.call(f"rtt {path} {mode.api_calls} {op}", [0])[0]
            api[op] = r
        for _ in range(mode.gil_blocks):
            for name in ("idle", "status", "ping", "telemetry"):
                ids: list[int] = []
                if name in ("status", "ping"):
                    ids = load.send(f"busy {path} {run_s} {name}")
                elif name == "telemetry":
                    ids = load.send(f"telemetry {path} {run_s} 1000")
                block = daemon_window(daemon, mode.gil_block_s, warmup=0.3)
                windows.setdefault(name, []).append(block)
                replies = load.replies(ids)
                if name in ("status", "ping"):
                    calls.setdefault(name, []).append(sum(r["calls_per_s"] for r in replies))
                elif name == "telemetry":
                    tel.extend(replies)
    gil: dict[str, Any] = {"clients": n, "sim": SIM_PLACEMENT, "window_s": mode.gil_block_s}
    for name, blocks in windows.items():
        s = summarize(blocks)
        entry = {
            "miss_rate": s["miss_rate"],
            "lateness_p50_us": s["lateness"]["p50_us"],
            "lateness_p99_us": s["lateness"]["p99_us"],
            "lateness_max_us": s["lateness"]["max_us"],
            "overruns": s["overruns"],
            "work_p99_us": s["work"]["p99_us"],
            "work_max_us": s["work"]["max_us"],
            "trips": s["trips"],
            "blocks_not_active": s["blocks_not_active"],
        }
        if name in calls:
            entry["requests_per_s"] = float(np.mean(calls[name]))
        windows_s = sum(b.seconds for b in blocks)
        if name == "telemetry" and tel:
            entry["records_per_s_per_client"] = float(np.mean([t["records_per_s"] for t in tel]))
            entry["dropped"] = int(sum(t["dropped"] for t in tel))
        entry["seconds"] = windows_s
        gil[name] = entry
    idle = gil["idle"]["miss_rate"]
    for name in ("status", "ping", "telemetry"):
        m = gil[name]["miss_rate"]
        gil[name]["miss_rate_vs_idle"] = m / idle if idle > 0 else (1.0 if m == 0 else math.inf)
    result = {
        "rtt_p50_us": api["ping"]["p50_us"],
        "rtt_p99_us": api["ping"]["p99_us"],
        "rtt_max_us": api["ping"]["max_us"],
        "op": "ping",
        "status_rtt_p50_us": api["status"]["p50_us"],
        "status_rtt_p99_us": api["status"]["p99_us"],
        "set_torque_rtt_p50_us": api["set_torque"]["p50_us"],
        "set_torque_rtt_p99_us": api["set_torque"]["p99_us"],
        "calls": mode.api_calls,
        "telemetry_records_per_s": gil["telemetry"].get("records_per_s_per_client", math.nan),
        "telemetry_rate_hz": 1000.0,
        "telemetry_dropped": gil["telemetry"].get("dropped", 0),
        "client": "separate process (sea_daemon.bench.apiload) over the Unix socket",
        "source": "sea_daemon.bench.loop (in-process daemon, actuator enabled)",
    }
    return gil, result
