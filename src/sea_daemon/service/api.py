"""The daemon's local API: a Unix socket (mode 0660, peer credentials checked), JSON lines.

One server thread multiplexes every client with `selectors` on non-blocking sockets, so a slow
or vanished client never blocks the loop or other clients: input lines are bounded, output is
a bounded buffer, and a telemetry subscriber that cannot keep up has samples dropped and
counted instead of an ever-growing queue. Requests that change the actuator run inside a
control cycle (`Engine.submit`); every bad request gets a clear error and changes nothing.
"""

from __future__ import annotations

import contextlib
import grp
import logging
import math
import os
import pwd
import selectors
import socket
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sea_daemon.config import Config
from sea_daemon.control.law import Estimator
from sea_daemon.control.safety import TripReason
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.errors import ApiError, ConfigError, SeaError
from sea_daemon.profiles import profile_from_mapping
from sea_daemon.protocol.messages import DriveState
from sea_daemon.service import wire
from sea_daemon.service.engine import ESTIMATORS, Engine
from sea_daemon.service.recorder import CanRing, Recorder, run_directory
from sea_daemon.service.telemetry import FIELDS, Cursor

log = logging.getLogger(__name__)

OUT_BUFFER_MAX = 1 << 20
#: Telemetry is dropped (and counted) once this much output waits for a client to read it.
TELEMETRY_BACKLOG_MAX = 64 << 10
TELEMETRY_BATCH_MAX = 2000


def default_socket_path() -> str:
    """$XDG_RUNTIME_DIR/sea-daemon.sock, else /run/sea-daemon.sock (root) or /tmp/sea-daemon-UID."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return str(Path(runtime) / "sea-daemon.sock")
    if os.geteuid() == 0:
        return "/run/sea-daemon.sock"
    return f"/tmp/sea-daemon-{os.geteuid()}.sock"


def peer_credentials(sock: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the process at the other end of a Unix socket (SO_PEERCRED)."""
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    pid, uid, gid = struct.unpack("3i", raw)
    return pid, uid, gid


@dataclass(slots=True)
class Client:
    """One connected client's buffers and subscription."""

    sock: socket.socket
    uid: int
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    cursor: Cursor | None = None
    decimation: int = 1
    fields: tuple[int, ...] | None = None
    dropped: int = 0
    closing: bool = False


class ApiServer:
    """Serves the API for one engine until `stop` is called."""

    def __init__(
        self,
        engine: Engine,
        cfg: Config,
        socket_path: str | None = None,
        can_ring: CanRing | None = None,
        calibration_id: str = "",
    ) -> None:
        self.engine = engine
        self.cfg = cfg
        self.path = socket_path or cfg.api.socket_path or default_socket_path()
        self.can_ring = can_ring
        self.calibration_id = calibration_id
        self.selector = selectors.DefaultSelector()
        self.clients: dict[int, Client] = {}
        self.recorder: Recorder | None = None
        self.last_recording: dict[str, Any] = {}
        self.requests = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._allowed_gid = grp.getgrnam(cfg.api.group).gr_gid if cfg.api.group else None
        self._listener = self._listen()

    # -- set-up ------------------------------------------------------------------------------

    def _listen(self) -> socket.socket:
        path = Path(self.path)
        if path.exists():
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(str(path))
            except OSError:
                path.unlink()  # a stale socket from a daemon that died
            else:
                probe.close()
                raise SeaError(f"another daemon is already serving {path}")
        path.parent.mkdir(parents=True, exist_ok=True)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o117)
        try:
            sock.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o660)
        if self._allowed_gid is not None:
            with contextlib.suppress(PermissionError):
                os.chown(path, -1, self._allowed_gid)
        sock.listen(16)
        sock.setblocking(False)
        self.selector.register(sock, selectors.EVENT_READ, None)
        log.info("API listening on %s (mode 0660)", path)
        return sock

    def start(self) -> None:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve, name="sea-api", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop serving, close every client and remove the socket file."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.recorder is not None:
            self.recorder.stop()
            self.recorder = None
        for c in list(self.clients.values()):
            self._close(c)
        with contextlib.suppress(OSError):
            self.selector.unregister(self._listener)
        self._listener.close()
        with contextlib.suppress(FileNotFoundError):
            Path(self.path).unlink()
        self.selector.close()

    # -- the server loop -----------------------------------------------------------------------

    def serve(self) -> None:
        """Multiplex clients until stopped."""
        while not self._stop.is_set():
            for key, mask in self.selector.select(timeout=0.01):
                if key.data is None:
                    self._accept()
                    continue
                client: Client = key.data
                if mask & selectors.EVENT_READ:
                    self._read(client)
                if mask & selectors.EVENT_WRITE and not client.closing:
                    self._flush(client)
            self._push_telemetry()
            if self.recorder is not None and self.engine.profile_done_event.is_set():
                self._maybe_stop_profile_recording()

    def _accept(self) -> None:
        try:
            sock, _ = self._listener.accept()
        except BlockingIOError:
            return
        _, uid, gid = peer_credentials(sock)
        if not self._allowed(uid, gid):
            log.warning("API: refused a client with uid %d gid %d", uid, gid)
            with contextlib.suppress(OSError):
                sock.sendall(wire.encode_error(None, "forbidden", "peer credentials not allowed"))
            sock.close()
            return
        if len(self.clients) >= self.cfg.api.max_clients:
            with contextlib.suppress(OSError):
                sock.sendall(wire.encode_error(None, "busy", "too many clients"))
            sock.close()
            return
        sock.setblocking(False)
        client = Client(sock, uid)
        self.clients[sock.fileno()] = client
        self.selector.register(sock, selectors.EVENT_READ, client)

    def _allowed(self, uid: int, gid: int) -> bool:
        if uid in (0, os.geteuid()):
            return True
        if self._allowed_gid is None:
            return False
        if gid == self._allowed_gid:
            return True
        try:
            name = pwd.getpwuid(uid).pw_name
            return self._allowed_gid in os.getgrouplist(name, gid)
        except KeyError:
            return False

    def _read(self, client: Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(client)
            return
        if not data:
            self._close(client)
            return
        client.inbuf += data
        while True:
            nl = client.inbuf.find(b"\n")
            if nl < 0:
                if len(client.inbuf) > wire.MAX_LINE_BYTES:
                    self._send(client, wire.encode_error(None, "too_large", "request line too long"))
                    client.inbuf.clear()
                    client.closing = True
                    self._flush(client)
                    self._close(client)
                return
            line = bytes(client.inbuf[:nl])
            del client.inbuf[: nl + 1]
            if line.strip():
                self._send(client, self.handle_line(line, client))

    def handle_line(self, line: bytes, client: Client | None = None) -> bytes:
        """Answer one request line (never raises)."""
        self.requests += 1
        rid: int | None = None
        try:
            rid, op, args = wire.parse_request(line)
            result = self._dispatch(op, args, client)
            return wire.encode_reply(rid, result)
        except ApiError as exc:
            self.errors += 1
            return wire.encode_error(rid, exc.code, str(exc).split(": ", 1)[-1])
        except ConfigError as exc:
            self.errors += 1
            return wire.encode_error(rid, "bad_profile", str(exc))
        except (ValueError, TimeoutError) as exc:
            self.errors += 1
            return wire.encode_error(rid, "refused", str(exc))
        except Exception as exc:
            self.errors += 1
            log.exception("API: internal error")
            return wire.encode_error(rid, "internal", f"{type(exc).__name__}: {exc}")

    # -- operations ----------------------------------------------------------------------------

    def _dispatch(self, op: str, args: dict[str, Any], client: Client | None) -> Any:
        e = self.engine
        lim = self.cfg.limits
        if op == "status":
            return self.status()
        if op == "enable":
            return e.submit(e.do_enable)
        if op == "disable":
            return e.submit(e.do_disable)
        if op == "estop":
            return e.submit(e.do_estop)
        if op == "clear":
            return e.submit(e.do_clear)
        if op == "set_torque":
            value, hold = args["value"], args["hold"]
            if abs(value) > lim.torque_max:
                raise ApiError(
                    "out_of_range", f"|{value}| N m exceeds limits.torque_max {lim.torque_max} N m"
                )
            if hold > lim.command_hold_max:
                raise ApiError(
                    "out_of_range",
                    f"hold {hold} s exceeds limits.command_hold_max {lim.command_hold_max} s",
                )
            return e.submit(e.do_set_torque(value, hold))
        if op == "run_profile":
            return self._run_profile(args)
        if op == "stop_profile":
            return e.submit(e.do_stop_profile)
        if op == "wait_profile":
            done = e.profile_done_event.wait(args.get("timeout", 0.0))
            return {"done": done, "profiles_done": e.profiles_done}
        if op == "set_estimator":
            return e.submit(e.reconfigure(estimator=ESTIMATORS[args["estimator"]]))
        if op == "set_omega_q":
            hz = args["hz"]
            nyquist = e.rate_hz / 2.0
            if hz >= 0.45 * e.rate_hz:
                raise ApiError(
                    "out_of_range",
                    f"omega_q {hz} Hz must stay below {0.45 * e.rate_hz:.0f} Hz (Nyquist {nyquist:.0f} Hz)",
                )
            return e.submit(e.reconfigure(omega_q=2.0 * math.pi * hz))
        if op == "set_gains":
            if not args:
                raise ApiError("bad_args", "set_gains: give kp and/or kd")
            pd = e.coeffs.params.pd
            new_pd = type(pd)(**{**_fields(pd), **args})
            return e.submit(e.reconfigure(pd=new_pd))
        if op == "subscribe":
            if client is None:
                raise ApiError("bad_request", "subscribe needs a connection")
            return self._subscribe(client, args)
        if op == "unsubscribe":
            if client is not None:
                client.cursor = None
            return "ok"
        if op == "record_start":
            return self._record_start(args.get("name"))
        if op == "record_stop":
            return self._record_stop()
        raise ApiError("unknown_op", op)  # pragma: no cover - parse_request checked it

    def _run_profile(self, args: dict[str, Any]) -> Any:
        e = self.engine
        source = args.get("source", "<api>")
        profile = profile_from_mapping(args["profile"], str(source), self.cfg.limits.torque_max)
        reference = profile.compile(e.rate_hz)
        recording = None
        if args.get("record"):
            recording = self._record_start(f"{profile.name}-{_stamp()}", profile=profile.name)
            self._record_for_profile = True
        try:
            result = e.submit(e.do_run_profile(profile.name, reference))
        except Exception:
            if recording is not None:
                self._record_stop()
            raise
        return {
            "started": result,
            "name": profile.name,
            "duration": profile.duration,
            "recording": recording,
        }

    _record_for_profile = False

    def _maybe_stop_profile_recording(self) -> None:
        if self._record_for_profile and self.engine.profile_start < 0:
            self._record_for_profile = False
            self._record_stop()

    def _subscribe(self, client: Client, args: dict[str, Any]) -> Any:
        rate = min(args["rate_hz"], self.cfg.api.telemetry_max_hz, self.engine.rate_hz)
        names = args.get("fields")
        idx: tuple[int, ...] | None = None
        if names is not None:
            unknown = [n for n in names if n not in FIELDS]
            if unknown:
                raise ApiError("bad_args", f"unknown telemetry fields {unknown}")
            idx = tuple(FIELDS.index(n) for n in names)
        client.cursor = self.engine.telemetry.cursor(from_now=True)
        client.decimation = max(1, round(self.engine.rate_hz / rate))
        client.fields = idx
        client.dropped = 0
        return {"fields": list(names or FIELDS), "rate_hz": self.engine.rate_hz / client.decimation}

    def _record_start(self, name: str | None, profile: str = "") -> Any:
        if self.recorder is not None:
            raise ApiError("busy", f"already recording to {self.recorder.directory}")
        run_name = name or f"run-{_stamp()}"
        directory = run_directory(self.cfg.recording.directory, run_name)
        rec = Recorder(
            directory,
            self.engine.telemetry,
            self.can_ring,
            self.cfg,
            extra_meta={
                "calibration_id": self.calibration_id,
                "profile": profile,
                "rate_hz": self.engine.rate_hz,
                "estimator": Estimator(self.engine.coeffs.estimator).name,
                "omega_q_hz": self.engine.coeffs.params.omega_q / (2 * math.pi),
            },
            can_format=self.cfg.recording.can_log_format,
        )
        rec.start()
        self.recorder = rec
        return {"directory": str(directory)}

    def _record_stop(self) -> Any:
        if self.recorder is None:
            raise ApiError("not_recording", "no recording in progress")
        summary = self.recorder.stop()
        self.recorder = None
        self.last_recording = summary
        return summary

    def status(self) -> dict[str, Any]:
        """A snapshot for `sea status` and the dashboard (read without stopping the loop)."""
        e = self.engine
        act = e.actuator
        stats = e.loop_stats
        latest = e.telemetry.latest()
        latched = e.safety.latched
        params = e.coeffs.params
        out: dict[str, Any] = {
            "lifecycle": act.state.value,
            "actuator_error": act.error,
            "actuator_id": self.cfg.actuator.id,
            "calibration_id": self.calibration_id,
            "enabled": act.state is Lifecycle.ACTIVE,
            "drive_state": _enum_name(DriveState, act.drive.drive_state),
            "drive_fault": act.drive.fault_code,
            "active_limit": act.drive.active_limit,
            "trip": None if latched is None else latched.name,
            "trip_code": 0 if latched is None else int(latched),
            "trip_detail": e.trip_detail,
            "trip_time": e.trip_time if latched is not None else None,
            "estimator": Estimator(e.coeffs.estimator).name.lower(),
            "omega_q_hz": params.omega_q / (2 * math.pi),
            "kp": params.pd.kp,
            "kd": params.pd.kd,
            "feedforward": params.pd.feedforward,
            "rate_hz": e.rate_hz,
            "cycle": e.cycle_count,
            "time": e.now,
            "profile": e.profile_name if e.profile_start >= 0 else None,
            "profile_progress": _progress(e),
            "recording": None if self.recorder is None else self.recorder.summary(),
            "last_recording": self.last_recording or None,
            "torque_sensor": act.tsensor.present,
            "events": [f"{t:.3f} {text}" for t, text in e.events[-10:]],
            "frames": {
                "total": act.counters.frames,
                "unknown_id": act.counters.unknown_id,
                "bad_length": act.counters.bad_length,
                "bad_value": act.counters.bad_value,
                "error_frames": act.counters.error_frames,
                "per_node": {str(k): v for k, v in act.counters.per_node.items()},
                "lost_drive": act.drive.seq.lost,
                "lost_spring": act.spring.seq.lost,
                "lost_tsensor": act.tsensor.seq.lost,
                "stale_drive": act.drive.seq.repeats,
                "stale_spring": act.spring.seq.repeats,
                "stale_tsensor": act.tsensor.seq.repeats,
                "last_error": act.counters.last_error,
            },
            "bus": {
                "interface": e.bus.interface,
                "channel": e.bus.channel,
                "sent": e.bus.sent,
                "state": e.bus.state,
                "error": e.bus_error,
            },
            "api": {"clients": len(self.clients), "requests": self.requests, "errors": self.errors},
        }
        if stats is not None:
            lat, work = stats.lateness_dist(), stats.work_dist()
            out["loop"] = {
                "lateness_us": {
                    "p50": lat.p50_us,
                    "p99": lat.p99_us,
                    "p999": lat.p999_us,
                    "max": lat.max_us,
                },
                "work_us": {
                    "p50": work.p50_us,
                    "p99": work.p99_us,
                    "p999": work.p999_us,
                    "max": work.max_us,
                },
                "overruns": stats.overruns,
                "missed": stats.missed,
                "miss_rate": stats.miss_rate,
                "cycles": stats.cycles,
            }
        if latest is not None:
            out["telemetry"] = dict(zip(FIELDS, latest, strict=True))
        return out

    # -- output ----------------------------------------------------------------------------------

    def _push_telemetry(self) -> None:
        for client in list(self.clients.values()):
            cur = client.cursor
            if cur is None or client.closing:
                continue
            lost_before = cur.lost
            records = cur.read(TELEMETRY_BATCH_MAX * client.decimation)
            client.dropped += (cur.lost - lost_before) // client.decimation
            if not records:
                continue
            picked = [r for r in records if r[1] % client.decimation == 0]
            if client.fields is not None:
                idx = client.fields
                picked = [tuple(r[i] for i in idx) for r in picked]
            if not picked:
                continue
            line = wire.encode_telemetry(picked, client.dropped)
            if len(client.outbuf) + len(line) > TELEMETRY_BACKLOG_MAX:
                client.dropped += len(picked)  # the client is not reading: drop, never queue
                continue
            self._send(client, line)

    def _send(self, client: Client, data: bytes) -> None:
        if len(client.outbuf) + len(data) > OUT_BUFFER_MAX:
            self._close(client)
            return
        client.outbuf += data
        self._flush(client)

    def _flush(self, client: Client) -> None:
        if not client.outbuf:
            return
        try:
            sent = client.sock.send(client.outbuf)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self._close(client)
            return
        del client.outbuf[:sent]
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.outbuf else 0)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.modify(client.sock, events, client)

    def _close(self, client: Client) -> None:
        fd = client.sock.fileno()
        self.clients.pop(fd, None)
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.selector.unregister(client.sock)
        client.sock.close()


def _fields(obj: Any) -> dict[str, Any]:
    import dataclasses

    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _progress(e: Engine) -> float | None:
    if e.profile_start < 0 or not e.profile_ref:
        return None
    return max(0.0, min(1.0, (e.cycle_count - e.profile_start) / len(e.profile_ref)))


def _enum_name(enum: Any, value: int) -> str:
    try:
        return str(enum(value).name)
    except ValueError:
        return str(value)


def _stamp() -> str:
    import time

    return time.strftime("%Y%m%d-%H%M%S")


__all__ = ["ApiServer", "TripReason", "default_socket_path", "peer_credentials"]
