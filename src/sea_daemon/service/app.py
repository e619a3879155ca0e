"""The daemon process: ordered start, the real-time loop, the API, and reverse stop in `finally`.

Start: config (given) -> bus -> devices (configure: boards answer, versions checked) -> loop ->
API -> readiness (systemd NOTIFY_SOCKET). Stop, in reverse, always: the API closes, the drive is
commanded to zero torque and disabled (ESTOP on the bus when the stop is a trip or a signal),
the loop ends, the bus closes.

With `sim=True` the simulated SEA is started with the daemon, in one of two places:
- `sim_process=True` (what `sea daemon --sim` does): `sea sim` in a child process, at SCHED_FIFO
  one below the loop, on a `sea_pipe` link (`sea_daemon.pipebus`). The simulator has its own GIL,
  so none of its work lands in the loop's cycle; the child dies with the daemon (PDEATHSIG).
- otherwise: in a thread of this process on the bus named by `interface` (the in-process
  `loopback` or python-can's `virtual`). It shares the GIL with the loop; tests use it because
  it starts in milliseconds rather than the child's second of imports.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can

from sea_daemon.canbus import CanBus
from sea_daemon.config import Config, to_mapping
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.errors import DeviceError, SeaError
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.runtime.clock import MonotonicClock
from sea_daemon.runtime.loop import FixedRateLoop, LoopStats
from sea_daemon.runtime.rt import RealtimeReport, apply_realtime
from sea_daemon.service.api import ApiServer
from sea_daemon.service.engine import Engine
from sea_daemon.service.recorder import CanRing
from sea_daemon.service.telemetry import FIELDS

log = logging.getLogger(__name__)

#: How long boards may take to answer the version request (asked again every 0.5 s meanwhile).
CONFIGURE_WAIT_S = 10.0
LOOP_START_WAIT_S = 60.0
#: How long the simulator's child process may take to open its end of the link (imports).
SIM_START_WAIT_S = 30.0
PR_SET_PDEATHSIG = 1
#: The simulator process polls from this long before the loop's next frame is due [us]: a
#: sleeping receiver made each send wake its CPU (20 us of the loop's cycle, sim.runner).
SIM_ANTICIPATE_US = 150.0


def codec_for(cfg: Config) -> Codec:
    """The DBC codec with this config's node ids."""
    ids = cfg.bus.node_ids
    return load_codec(
        node_ids={
            "HOST": ids.host,
            "DRIVE": ids.drive,
            "SPRING": ids.spring,
            "TSENSOR": ids.tsensor,
        }
    )


def sd_notify(state: str) -> bool:
    """Tell systemd (Type=notify) about `state` when NOTIFY_SOCKET is set; True if sent."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):
        addr = "\0" + addr[1:]
    with contextlib.suppress(OSError), socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.connect(addr)
        s.sendall(state.encode())
        return True
    return False


@dataclass
class Daemon:
    """Everything the daemon started, so `stop` can take it down in reverse order."""

    cfg: Config
    interface: str
    channel: str
    sim: bool = False
    sim_process: bool = False
    socket_path: str | None = None
    rate_hz: float | None = None
    calibration_id: str = ""
    force_calibration: bool = False
    engine: Engine | None = None
    api: ApiServer | None = None
    bus: CanBus | None = None
    loop: FixedRateLoop | None = None
    rt_report: RealtimeReport | None = None
    stop_event: threading.Event = field(default_factory=threading.Event)
    shutdown: threading.Event = field(default_factory=threading.Event)
    _loop_thread: threading.Thread | None = None
    _sim_thread: threading.Thread | None = None
    _sim_stop: threading.Event = field(default_factory=threading.Event)
    _sim_bus: Any = None
    _sim_child: subprocess.Popen[bytes] | None = None
    _sim_dir: tempfile.TemporaryDirectory[str] | None = None
    _loop_error: BaseException | None = None

    def start(self) -> None:
        """Ordered start; raises a SeaError subclass (with its exit code) on failure."""
        cfg = self.cfg
        codec = codec_for(cfg)
        if cfg.calibration:
            # refuses a foreign or stale calibration (CalibrationError) unless forced
            from sea_daemon.calibration.store import apply_calibration

            force = self.force_calibration
            cfg, cal = apply_calibration(cfg, cfg.calibration, codec.protocol_version, force=force)
            self.cfg, self.calibration_id = cfg, cal.id
        if self.sim and self.sim_process:
            self.interface = "sea_pipe"
        elif self.sim:
            self._start_sim(codec)
        self.bus = CanBus(
            self.interface,
            self.channel,
            cfg.bus.bitrate,
            receive_buffer_bytes=cfg.bus.receive_buffer_bytes,
            raw=self._loopback() if self.interface == "loopback" else None,
        )
        if self.sim and self.sim_process:
            self._start_sim_process()
        engine = Engine(cfg, codec, self.bus, self.rate_hz)
        self.engine = engine
        engine.telemetry.prefill(len(FIELDS))  # the ring's memory up front: RSS flat from start
        bus = self.bus
        # SocketCAN: kernel receive filters, frames of other ids never reach the loop (error
        # frames do); other backends deliver everything and the actuator counts unknown ids
        bus.set_receive_ids(engine.actuator.receive_ids())
        can_ring = CanRing(4096)
        engine.on_frames = can_ring.push
        stats = LoopStats()
        engine.loop_stats = stats

        def cycle(now: float, period: float) -> None:
            engine.lateness = stats.last_lateness
            engine.work = stats.last_work
            engine.consecutive_overruns = stats.consecutive_overruns
            engine.bus_off = bus.bus_off  # from error frames drained in the previous cycle
            engine.cycle(now, period)

        rt = cfg.loop.realtime
        self.loop = FixedRateLoop(
            cycle,
            engine.rate_hz,
            MonotonicClock(),
            spin_s=rt.spin_us * 1e-6,
            stats=stats,
            read_ahead=engine.read_ahead if cfg.loop.read_ahead else None,
        )
        self._loop_thread = threading.Thread(target=self._run_loop, name="sea-loop", daemon=True)
        self._loop_thread.start()
        # The loop's real-time set-up (mlockall of the whole process) can take seconds on a slow
        # or emulated machine: wait for the loop to take the request, not a fixed 2 s.
        engine.submit(engine.actuator.configure, timeout=None)
        deadline = time.monotonic() + LOOP_START_WAIT_S
        while engine.actuator.state is Lifecycle.UNCONFIGURED and time.monotonic() < deadline:
            if not self._loop_thread.is_alive():
                raise DeviceError(f"control loop died at start: {self._loop_error!r}")
            time.sleep(0.01)
        if engine.actuator.state is Lifecycle.UNCONFIGURED:
            raise DeviceError(f"control loop did not start within {LOOP_START_WAIT_S:.0f} s")
        deadline = time.monotonic() + CONFIGURE_WAIT_S
        act = engine.actuator
        while time.monotonic() < deadline:
            if act.state is Lifecycle.ERROR and act.error.startswith("no VERSION answer"):
                # boards still booting (or a slow bus): ask again until the deadline
                engine.submit(act.configure, timeout=None)
                while act.state is Lifecycle.ERROR and time.monotonic() < deadline:
                    time.sleep(0.01)
            elif act.state is not Lifecycle.CONFIGURING:
                break
            time.sleep(0.01)
        if engine.actuator.state is not Lifecycle.INACTIVE:
            raise DeviceError(f"boards not ready: {engine.actuator.error or engine.actuator.state.value}")
        self.api = ApiServer(engine, cfg, self.socket_path, can_ring, self.calibration_id, self.loop)
        self.api.start()
        sd_notify("READY=1")
        log.info(
            "daemon ready: %s:%s at %.0f Hz, estimator %s, API %s",
            self.interface,
            self.channel,
            engine.rate_hz,
            cfg.control.estimator,
            self.api.path,
        )

    def _start_sim(self, codec: Codec) -> None:
        from sea_daemon.sim.bench import SimulatedSea
        from sea_daemon.sim.runner import run_realtime

        if self.interface == "loopback":
            self._sim_bus = self._loopback()
        else:
            self._sim_bus = can.Bus(interface="virtual", channel=self.channel, ignore_config=True)
        sim = SimulatedSea(self.cfg, self._sim_bus, codec, None, start_time=MonotonicClock().now())
        priority = self.cfg.loop.realtime.sched_fifo_priority - 1

        def serve() -> None:
            # the simulated boards answer within the loop's cycle only if the kernel runs them
            # promptly: SCHED_FIFO just below the loop when permitted (measured: lateness p99
            # 2.3-3.7 ms -> 0.58 ms on this project's 2-vCPU machines); else stay as we are
            if priority > 0:
                with contextlib.suppress(OSError, AttributeError):
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            run_realtime(sim, MonotonicClock(), self._sim_stop)

        self._sim_thread = threading.Thread(target=serve, name="sea-sim", daemon=True)
        self._sim_thread.start()

    def _start_sim_process(self) -> None:
        """`sea sim` on the other end of this daemon's `sea_pipe` link, in a child process; wait
        until it has opened its end (its output goes to a log file, quoted if it fails)."""
        import yaml

        from sea_daemon.pipebus import peer_present

        assert self.bus is not None
        mapping = to_mapping(self.cfg)
        mapping["calibration"] = ""  # the plant is the config's `sim` section, not a calibration
        self._sim_dir = tempfile.TemporaryDirectory(prefix="sea-sim-")
        cfg_path = os.path.join(self._sim_dir.name, "sim-config.yaml")
        log_path = os.path.join(self._sim_dir.name, "sim.log")
        with open(cfg_path, "w", encoding="utf-8") as fh:
            yaml.safe_dump(mapping, fh, sort_keys=False)
        priority = max(0, self.cfg.loop.realtime.sched_fifo_priority - 1)
        cmd = [sys.executable, "-m", "sea_daemon.cli", "sim", "--interface", "sea_pipe"]
        cmd += ["--channel", self.channel, "--config", cfg_path, "--priority", str(priority)]
        cmd += ["--mlockall"] if self.cfg.loop.realtime.mlockall else []
        cmd += ["--anticipate-us", str(SIM_ANTICIPATE_US)]
        with open(log_path, "wb") as log_file:
            self._sim_child = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )
        peer_end = 1 - int(getattr(self.bus.raw, "end", 0))
        deadline = time.monotonic() + SIM_START_WAIT_S
        while not peer_present(self.channel, peer_end):
            if self._sim_child.poll() is not None or time.monotonic() > deadline:
                with open(log_path, encoding="utf-8", errors="replace") as fh:
                    tail = fh.read()[-2000:]
                raise DeviceError(f"the simulator process did not start: {tail.strip() or 'no output'}")
            time.sleep(0.02)
        log.info("simulated SEA: child process %d on sea_pipe %r", self._sim_child.pid, self.channel)

    def _stop_sim_process(self) -> None:
        child = self._sim_child
        if child is not None:
            if child.poll() is None:
                child.terminate()
                try:
                    child.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait(timeout=3.0)
            self._sim_child = None
        if self._sim_dir is not None:
            self._sim_dir.cleanup()
            self._sim_dir = None

    def _loopback(self) -> can.BusABC:
        """An in-process `LoopbackBus` on this daemon's channel: `sea daemon --sim`'s bus.

        python-can's `virtual` bus deep-copies every frame and shares its queue locks with the
        simulator thread: the loop's work per cycle was 143 us p50 on it, 73 us on the loopback."""
        from sea_daemon.sim.loopback import LoopbackBus

        return LoopbackBus(self.channel)

    def _run_loop(self) -> None:
        assert self.loop is not None
        try:
            self.rt_report = apply_realtime(self.cfg.loop.realtime)
            self.loop.run(self.stop_event)
        except BaseException as exc:
            self._loop_error = exc
            log.exception("control loop died")
            self.shutdown.set()

    def wait(self, duration: float | None = None) -> None:
        """Block until a signal, a loop failure or `duration` seconds."""
        self.shutdown.wait(duration)

    def stop(self, estop: bool = False) -> None:
        """Stop: zero torque + disable (+ ESTOP) first, then API, loop, bus, simulator.

        The safe command goes out before anything slow (closing clients and recordings took up to
        0.3 s), so a SIGTERM never leaves torque applied while the daemon tidies up.
        """
        sd_notify("STOPPING=1")
        engine = self.engine
        loop_alive = self._loop_thread is not None and self._loop_thread.is_alive()
        if engine is not None and loop_alive:
            with contextlib.suppress(Exception):
                engine.submit(engine.do_estop if estop else engine.do_disable, timeout=0.5)
                # a few cycles so the disabling commands reach the drive
                time.sleep(max(0.01, 5.0 / engine.rate_hz))
        elif engine is not None and self.bus is not None:
            # the loop is gone: send the safe command ourselves
            with contextlib.suppress(Exception):
                engine.actuator.deactivate("shutdown")
                for fid, data in engine.actuator.outgoing(0.0):
                    self.bus.send(fid, data)
                fid, data = engine.actuator.estop_frame(3)
                self.bus.send(fid, data)
        if self.api is not None:
            self.api.stop()
            self.api = None
        self.stop_event.set()
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=2.0)
        if self.rt_report is not None:
            self.rt_report.release()  # idle CPUs may halt again
        if self.bus is not None:
            self.bus.close()
        self._sim_stop.set()
        if self._sim_thread is not None:
            self._sim_thread.join(timeout=2.0)
        if self._sim_bus is not None:
            with contextlib.suppress(Exception):
                self._sim_bus.shutdown()
        self._stop_sim_process()
        log.info("daemon stopped")


def _die_with_parent() -> None:
    """In the simulator's child, before exec: SIGTERM when the daemon dies, even by SIGKILL."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def run_daemon(daemon: Daemon, duration: float | None = None) -> int:
    """Run until SIGINT/SIGTERM (or `duration`); always stop in reverse order. Returns exit code."""
    got_signal: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        got_signal.append(signum)
        daemon.shutdown.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        daemon.start()
        daemon.wait(duration)
        return 1 if daemon._loop_error else 0
    except SeaError as exc:
        log.error("%s", exc)
        return exc.exit_code
    finally:
        # a signal is an e-stop: zero torque, disable, ESTOP frame, then exit
        daemon.stop(estop=bool(got_signal))
        for s, handler in previous.items():
            signal.signal(s, handler)
