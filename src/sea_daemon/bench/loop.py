"""Real-time loop figures: work per cycle, lateness and misses against a bare loop, the highest
rate, the API's effect on the loop (GIL) and the API's own round trips.

"Daemon" is the real thing as `sea daemon --sim` runs it: `service.app.Daemon` with its
`Engine` cycle (drain, decode, law + safety, encode, send) in `runtime.loop.FixedRateLoop` on
the real-time thread (SCHED_FIFO, mlockall, timer slack, gc frozen, sleep-then-spin), with the
simulated SEA in a child process (`sea sim` at SCHED_FIFO one below the loop) on the other end
of a `sea_pipe` link (AF_UNIX datagrams): the simulator has its own GIL, so none of its work
lands in the loop's cycle; what it costs the loop is the link's system calls. "Bare" is the same
`FixedRateLoop` with the same real-time set-up and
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
from sea_daemon.runtime.rt import apply_realtime, cpuidle_driver, wants_idle_poll
from sea_daemon.service.app import Daemon
from sea_daemon.service.telemetry import FIELD_INDEX

log = logging.getLogger(__name__)

SIM_PLACEMENT = (
    "simulated SEA in a child process of the daemon (`sea sim` at SCHED_FIFO one below the loop) on "
    "a sea_pipe link (AF_UNIX datagrams), as `sea daemon --sim` runs it: it does not share the GIL; "
    "the loop in its own process too (the GIL and breakdown rows: a loop thread of the service)"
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
        report = apply_realtime(rt)
        try:
            loop.run(stop)
        finally:
            report.release()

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
    if daemon.engine is None:
        return _ensure_active_over_link(daemon, torque)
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


def _ensure_active_over_link(daemon: Daemon, torque: float) -> bool:
    """`ensure_active` for a loop in its own process: the same steps as commands."""
    link = daemon.link
    assert link is not None
    state = link.fresh_snapshot()
    for attempt in range(ENABLE_ATTEMPTS):
        if state.get("lifecycle") == "active" and state.get("trip") is None:
            break
        try:
            if state.get("trip") is not None:
                time.sleep(0.1)
                link.call("clear")
            link.call("enable")
        except (ValueError, TimeoutError) as exc:
            log.warning("benchmark daemon: enable attempt %d refused: %s", attempt + 1, exc)
        deadline = time.monotonic() + 1.0
        while (state := link.fresh_snapshot()).get("lifecycle") != "active" and time.monotonic() < deadline:
            time.sleep(0.01)
    if state.get("lifecycle") != "active":
        log.warning("benchmark daemon did not enable (%s): measuring it disabled", state.get("trip"))
        return False
    link.call("set_torque", torque, daemon.cfg.limits.command_hold_max)
    return True


@contextmanager
def running_daemon(
    cfg: Config, rate: float, workdir: Path, torque: float = 1.0, loop_process: bool = True
) -> Iterator[Daemon]:
    """A started `Daemon(sim=True, sim_process=True)` at `rate` (as `sea daemon --sim`), actuator
    enabled and holding `torque` [N m]; the loop in its own process, or (`loop_process=False`,
    to look inside the cycle or at the API thread giving way) a thread of this one."""
    n = next(_names)
    daemon = Daemon(
        cfg,
        "sea_pipe",
        f"sea-bench-{os.getpid()}-{n}",
        sim=True,
        sim_process=True,
        socket_path=str(workdir / f"bench-{n}.sock"),
        rate_hz=rate,
        loop_process=loop_process,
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
    if daemon.engine is None:
        return _link_window(daemon, seconds, warmup)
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


def _link_window(daemon: Daemon, seconds: float, warmup: float) -> Block:
    """`daemon_window` for a loop in its own process: from the telemetry it writes (each record
    carries the previous cycle's lateness and work) and its counters."""
    link = daemon.link
    assert link is not None
    time.sleep(warmup)
    ensure_active(daemon)
    cursor = link.telemetry.cursor(from_now=True)
    before = link.fresh_snapshot()
    time.sleep(seconds)
    rows = cursor.read()
    after = link.fresh_snapshot()
    i_late, i_work = FIELD_INDEX["lateness_us"], FIELD_INDEX["work_us"]
    lat = np.array([r[i_late] for r in rows[1:]], dtype=float) * 1e-6
    work = np.array([r[i_work] for r in rows[1:]], dtype=float) * 1e-6
    c0, c1 = before.get("loop", {}), after.get("loop", {})
    block = Block(
        "daemon",
        link.rate_hz,
        seconds,
        lat,
        work,
        int(c1.get("cycles", 0) - c0.get("cycles", 0)),
        int(c1.get("missed", 0) - c0.get("missed", 0)),
        int(c1.get("overruns", 0) - c0.get("overruns", 0)),
    )
    seen = set(before.get("events", []))
    block.trips = [e for e in after.get("events", []) if "trip" in e and e not in seen]
    block.active = after.get("lifecycle") == "active"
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


def realtime_note(rt: RealtimeConfig) -> str:
    """The real-time set-up both loops ran with, in words, for the report."""
    parts = [f"SCHED_FIFO {rt.sched_fifo_priority}" if rt.sched_fifo_priority else "SCHED_OTHER"]
    parts += ["mlockall"] if rt.mlockall else []
    parts += [f"sleep then spin {rt.spin_us:g} us", f"timer slack {rt.timer_slack_ns} ns"]
    driver = cpuidle_driver()
    if rt.cpu_dma_latency_us >= 0:
        by = f"read by cpuidle driver {driver}" if driver != "none" else "not read: no cpuidle driver"
        parts.append(f"CPU-latency request {rt.cpu_dma_latency_us} us ({by})")
    else:
        parts.append("no CPU-latency request (idle CPUs halt)")
    if wants_idle_poll(rt, driver):
        parts.append("an idle poller (SCHED_IDLE busy loop) on the loop's CPU, which the loop is pinned to")
    return ", ".join(parts)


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
    lateness["realtime"] = realtime_note(rt)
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


#: The GIL windows, interleaved: no clients, then each load with the server giving way to the
#: loop (`api.loop_guard_us`, the default) and without (suffix UNGUARDED), in the same daemon.
UNGUARDED = "_unguarded"
GIL_WINDOWS = (
    "idle",
    "status",
    "ping",
    "telemetry",
    "status" + UNGUARDED,
    "ping" + UNGUARDED,
    "telemetry" + UNGUARDED,
)


def gil_and_api(
    mode: Mode, cfg: Config, workdir: Path, load: ApiLoad
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Loop lateness at 1 kHz with 0 clients vs N busy client processes (issue 5's GIL question),
    with the server giving way to the loop and without, and the API's round trips and
    telemetry throughput, all against one daemon."""
    n = len(load.procs)
    windows: dict[str, list[Block]] = {}
    calls: dict[str, list[float]] = {}
    tel: dict[str, list[dict[str, Any]]] = {}
    run_s = mode.gil_block_s + 0.6
    # a loop thread: the question is what the API thread's GIL does to it (and the give-way)
    with running_daemon(cfg, 1000.0, workdir, loop_process=False) as daemon:
        assert daemon.api is not None
        path = daemon.api.path
        time.sleep(0.3)
        api: dict[str, Any] = {}
        for op in ("status", "ping", "set_torque"):
            r = load.call(f"rtt {path} {mode.api_calls} {op}", [0])[0]
            api[op] = r
        guard = daemon.api.loop_guard_s
        for _ in range(mode.gil_blocks):
            for name in GIL_WINDOWS:
                op = name.removesuffix(UNGUARDED)
                daemon.api.loop_guard_s = 0.0 if name.endswith(UNGUARDED) else guard
                ids: list[int] = []
                if op in ("status", "ping"):
                    ids = load.send(f"busy {path} {run_s} {op}")
                elif op == "telemetry":
                    ids = load.send(f"telemetry {path} {run_s} 1000")
                block = daemon_window(daemon, mode.gil_block_s, warmup=0.3)
                windows.setdefault(name, []).append(block)
                replies = load.replies(ids)
                if op in ("status", "ping"):
                    calls.setdefault(name, []).append(sum(r["calls_per_s"] for r in replies))
                elif op == "telemetry":
                    tel.setdefault(name, []).extend(replies)
        daemon.api.loop_guard_s = guard
    gil: dict[str, Any] = {
        "clients": n,
        "sim": SIM_PLACEMENT,
        "window_s": mode.gil_block_s,
        "loop_guard_us": cfg.api.loop_guard_us,
    }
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
        if name in tel:
            entry["records_per_s_per_client"] = float(np.mean([t["records_per_s"] for t in tel[name]]))
            entry["dropped"] = int(sum(t["dropped"] for t in tel[name]))
        entry["seconds"] = windows_s
        gil[name] = entry
    idle = gil["idle"]["miss_rate"]
    for name in GIL_WINDOWS[1:]:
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


# -- where a cycle's work goes ------------------------------------------------------------------

#: Engine.cycle's phases, each timed by a wrapper: (label, which object, attribute).
PHASES: tuple[tuple[str, str, str], ...] = (
    ("drain (bus read)", "bus", "drain"),
    ("ingest (decode, dispatch)", "actuator", "ingest"),
    ("lifecycle step", "actuator", "step"),
    ("client requests", "engine", "_serve_requests"),
    ("reference", "engine", "_reference"),
    ("control law (TFOB, PD, Kalman)", "module", "law_step"),
    ("safety supervisor", "module", "safety_step"),
    ("outgoing (encode)", "actuator", "outgoing"),
    ("send", "bus", "send_many"),
)  # the CAN ring is written only while a recording runs (loop_process.LoopHost.can_ring)


def _timed(fn: Any, sink: list[float], gate: list[bool] | None = None) -> Any:
    """`fn` with its call times appended to `sink` [s]; with `gate`, only while gate[0] is true
    (a phase inside the cycle, not the same call made by the read-ahead)."""
    clock = time.perf_counter

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        out = fn(*args, **kwargs)
        if gate is None or gate[0]:
            sink.append(clock() - t0)
        return out

    return timed


def wrapper_overhead_us() -> float:
    """What one timing wrapper adds to a call [us] (median of a hot loop): subtract per phase."""
    sink: list[float] = []

    def bare() -> None:
        return None

    noop = _timed(bare, sink)
    n = 20_000
    t0 = time.perf_counter()
    for _ in range(n):
        noop()
    t1 = time.perf_counter()
    for _ in range(n):
        bare()
    t2 = time.perf_counter()
    return max(0.0, ((t1 - t0) - (t2 - t1)) / n * 1e6)


def phase_breakdown(cfg: Config, workdir: Path, seconds: float) -> dict[str, Any]:
    """Where the work of a 1 kHz cycle goes: a daemon as `sea daemon --sim` runs it, with each
    phase of `Engine.cycle` wrapped in a perf_counter pair (the wrappers' own cost, measured, is
    reported beside). "rest" is the cycle minus its phases: building the law's and the
    supervisor's inputs, the telemetry record, bookkeeping. The read-ahead (the bus drained and
    decoded before the deadline, `loop.read_ahead`) is outside the cycle and reported apart."""
    from sea_daemon.service import engine as engine_module

    sinks: dict[str, list[float]] = {label: [] for label, _, _ in PHASES}
    total: list[float] = []
    in_cycle = [False]  # the drain and ingest of the read-ahead are not the cycle's phases
    saved = {name: getattr(engine_module, name) for _, owner, name in PHASES if owner == "module"}
    for label, owner, name in PHASES:
        if owner == "module":
            setattr(engine_module, name, _timed(saved[name], sinks[label]))
    try:
        with running_daemon(cfg, 1000.0, workdir, loop_process=False) as daemon:  # timed inside
            engine = daemon.engine
            assert engine is not None
            owners = {"bus": engine.bus, "actuator": engine.actuator, "engine": engine}
            for label, owner, name in PHASES:
                if owner != "module":
                    wrapped = _timed(getattr(owners[owner], name), sinks[label], in_cycle)
                    setattr(owners[owner], name, wrapped)
            cycle = _timed(engine.cycle, total)

            def gated_cycle(now: float, period: float) -> None:
                in_cycle[0] = True
                try:
                    cycle(now, period)
                finally:
                    in_cycle[0] = False

            engine.cycle = gated_cycle  # type: ignore[method-assign]
            stats = engine.loop_stats
            assert stats is not None
            time.sleep(0.3)
            ensure_active(daemon)
            for sink in (*sinks.values(), total):
                sink.clear()
            mark = _mark(stats)
            time.sleep(seconds)
            counts = {label: len(s) for label, s in sinks.items()}
            cycles = len(total)
            data = {label: np.array(s[:], dtype=float) for label, s in sinks.items()}
            cyc = np.array(total[:cycles], dtype=float)
            n = min(stats.cycles - mark.cycles, stats.size)
            idx = np.arange(stats.index - n, stats.index) % stats.size
            ahead = np.frombuffer(stats.read_ahead, dtype=np.float64)[idx].copy()
    finally:
        for name, fn in saved.items():
            setattr(engine_module, name, fn)
    per_cycle = {label: float(np.sum(v)) / max(1, cycles) * 1e6 for label, v in data.items()}
    phases = {
        label: {
            "p50_us": float(np.median(v)) * 1e6 if v.size else math.nan,
            "per_cycle_mean_us": per_cycle[label],
            "calls_per_cycle": counts[label] / max(1, cycles),
        }
        for label, v in data.items()
    }
    cycle_mean = float(np.mean(cyc)) * 1e6 if cyc.size else math.nan
    return {
        "cycles": cycles,
        "cycle_p50_us": float(np.median(cyc)) * 1e6 if cyc.size else math.nan,
        "cycle_mean_us": cycle_mean,
        "phases": phases,
        "rest_mean_us": cycle_mean - sum(per_cycle.values()),
        "read_ahead_p50_us": float(np.median(ahead)) * 1e6 if ahead.size else math.nan,
        "read_ahead_mean_us": float(np.mean(ahead)) * 1e6 if ahead.size else math.nan,
        "wrapper_overhead_us": wrapper_overhead_us(),
        "sim": SIM_PLACEMENT,
    }
