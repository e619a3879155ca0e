"""The daemon's local API: a Unix socket (mode 0660, peer credentials checked), JSON lines.

One server thread multiplexes every client with `selectors` on non-blocking sockets, so a slow
or vanished client never blocks the loop or other clients: input lines are bounded, output is
a bounded buffer, and a telemetry subscriber that cannot keep up has samples dropped and
counted instead of an ever-growing queue. It runs in the service process and reaches the loop
only through a `LoopLink`: requests that change the actuator are sent as commands and answered
when the loop has run them (the server thread never waits on the loop); a profile is validated
and planned here in O(segments) and sent as its plan; law coefficients are designed here.
Every bad request gets a clear error and changes nothing. TCP exists only when `api.tcp_port`
is set: loopback only, and a connection must `auth` with `api.token` first.

Admission: `api.max_clients` in all and `api.max_clients_per_uid` per user. A connection over
either cap is still accepted as a *limited* one that may only `ping`, `status` and `estop`
(`RESERVED_SLOTS` of them; a newer one evicts the oldest), so no number of idle or hostile
connections can keep an e-stop out.
"""

from __future__ import annotations

import contextlib
import dataclasses
import grp
import hmac
import ipaddress
import logging
import math
import os
import pwd
import re
import select
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from sea_daemon.assembly import ESTIMATORS
from sea_daemon.config import Config, ControlConfig
from sea_daemon.control.law import Estimator, make_law
from sea_daemon.control.safety import TripReason
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.errors import ApiError, ConfigError, SeaError
from sea_daemon.paths import runs_dir
from sea_daemon.profiles import ProfileMetrics, profile_from_mapping
from sea_daemon.protocol.messages import DriveState, fault_name, fault_text
from sea_daemon.runtime.loop import Distribution, FixedRateLoop
from sea_daemon.runtime.rt import set_timer_slack
from sea_daemon.service import wire
from sea_daemon.service.engine import LIFECYCLE_INDEX
from sea_daemon.service.link import LoopLink, LoopRequest
from sea_daemon.service.recorder import Recorder, run_directory
from sea_daemon.service.sockpath import claim_socket_path, default_socket_path
from sea_daemon.service.telemetry import FIELD_INDEX, FIELDS

log = logging.getLogger(__name__)

OUT_BUFFER_MAX = 1 << 20
#: A client's requests wait (unread by the server) while this much of its output is unsent.
OUT_BACKPRESSURE = 256 << 10
#: A client that has sent this much without reading the answers is disconnected.
INBUF_MAX = 4 * 65_536
#: Requests answered per client per server turn (fairness between clients).
LINES_PER_TURN = 32
#: Connections let in per listener event; the rest wait for the next turn.
ACCEPTS_PER_TURN = 64
#: Telemetry is dropped (and counted) once this much output waits for a client to read it.
TELEMETRY_BACKLOG_MAX = 64 << 10
TELEMETRY_BATCH_MAX = 2000
#: The processes' resident memory in `status` is at most this old [s] (two /proc reads).
PROCESSES_MAX_AGE_S = 0.5
#: Loop timing percentiles in `status` are at most this old [s] (see `_loop_dists`).
LOOP_STATS_MAX_AGE_S = 0.5
#: A request the loop has not served in this long is answered with a timeout error [s].
ENGINE_REPLY_TIMEOUT_S = 1.0
#: Closing a recording (the writer finishing its backlog) may take this long [s].
RECORDING_STOP_TIMEOUT_S = 60.0
TOKEN_MIN_LENGTH = 16
#: Connections over the caps that are still let in, for ping, status and estop only.
RESERVED_SLOTS = 8
LIMITED_OPS = frozenset({"ping", "status", "estop"})
#: Telemetry is sent to a subscriber at most this often [s]: batches, not a line per sample.
TELEMETRY_PUSH_S = 0.01
#: A turn with no subscriber waits this long at most for a socket [s] (under HEARTBEAT_S).
IDLE_WAIT_S = 0.05
#: Cycles of loop timing kept for the percentiles in `status`.
TIMING_WINDOW = 65_536
LIFECYCLES = list(LIFECYCLE_INDEX)
#: The server thread's timer slack [ns] while it gives way to the loop: its sleeps to a
#: cycle's end wake within this of the time asked (the kernel's default slack is 50 us).
GIVE_WAY_TIMER_SLACK_NS = 1000
#: A profile may inject at most this fraction of limits.deflection_max as measurement error.
INJECT_FRACTION_OF_DEFLECTION = 0.25
LOOPBACK_HOST = "127.0.0.1"


def peer_credentials(sock: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the process at the other end of a Unix socket (SO_PEERCRED)."""
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    pid, uid, gid = struct.unpack("3i", raw)
    return pid, uid, gid


def token_matches(given: str, expected: str) -> bool:
    """Constant-time token comparison (no early exit that would leak a prefix)."""
    return bool(expected) and hmac.compare_digest(given.encode(), expected.encode())


@dataclass(slots=True)
class Client:
    """One connected client's buffers, subscription and in-flight request."""

    sock: socket.socket
    uid: int
    transport: str = "unix"
    authed: bool = True
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    cursor: bool = False  # subscribed to telemetry
    decimation: int = 1
    fields: tuple[int, ...] | None = None
    dropped: int = 0
    closing: bool = False
    pending: Pending | None = None
    limited: bool = False  # admitted over a cap: ping, status and estop only
    subscribed_at: int = 0  # telemetry records before this one are not for it
    pushed_at: float = 0.0


@dataclass(slots=True)
class Pending:
    """A request answered later: by the loop (an engine action) or at a profile's end."""

    rid: int | None
    deadline: float
    request: LoopRequest | None = None
    then: Callable[[Any], Any] | None = None
    on_error: Callable[[], None] | None = None
    wait_profile: bool = False


class _WakingEvent(threading.Event):
    """A request's done-event that also wakes the server's selector when the loop sets it."""

    def __init__(self, wake: Callable[[], None]) -> None:
        super().__init__()
        self._wake = wake

    def set(self) -> None:
        super().set()
        self._wake()


class _Answered(Exception):
    """Raised by an operation that already sent its own answer (and closed the connection)."""


def _refuse_tripped(trip: int, snap: dict[str, Any]) -> NoReturn:
    """Refuse a torque command while `trip` is latched: its name, and the loop's detail of it."""
    detail = (snap.get("trip_detail") or "") if snap.get("trip_code") == trip else ""
    why = f"trip {TripReason(trip).name} is latched" + (f" ({detail})" if detail else "")
    raise ApiError("refused", f"{why}: clear it and enable first")


class _Later(Exception):
    """Raised by an operation whose answer comes later (carries the Pending)."""

    def __init__(self, pending: Pending) -> None:
        super().__init__("deferred")
        self.pending = pending


class ApiServer:
    """Serves the API for one engine until `stop` is called.

    Requests that change the actuator become engine actions answered when the loop has run
    them, so the server thread never waits on the loop: other clients are served meanwhile.
    Each connection's requests are answered in order (one in flight per connection).
    """

    def __init__(
        self,
        link: LoopLink,
        cfg: Config,
        socket_path: str | None = None,
        calibration_id: str = "",
        loop: FixedRateLoop | None = None,
    ) -> None:
        """`loop` only when the loop is a thread of this process (it then gives way to it)."""
        if cfg.api.tcp_port and len(cfg.api.token) < TOKEN_MIN_LENGTH:
            raise ConfigError(
                [
                    f"api.token: TCP (api.tcp_port {cfg.api.tcp_port}) needs a token of "
                    f"{TOKEN_MIN_LENGTH}+ characters"
                ],
                "config",
            )
        self.link = link
        self.cfg = cfg
        self.path = socket_path or cfg.api.socket_path or default_socket_path()
        # absolute from here on (a relative one is the working directory's now), and in status
        self.runs_dir = runs_dir(cfg.recording.directory)
        self.can_ring = link.can_ring
        self.calibration_id = calibration_id
        # which timing limits hold and why (runtime.host; the daemon sets it at start)
        self.limits_in_force: dict[str, Any] = {}
        # Python work only in the gaps between the loop's cycles (FixedRateLoop.give_way);
        # loop_guard_s 0 turns it off (the benchmark flips it to measure both ways)
        self.loop = loop
        self.loop_guard_s = cfg.api.loop_guard_us * 1e-6
        self.gave_way_s = 0.0  # time spent waiting for cycles to end [s]
        self.selector = selectors.DefaultSelector()
        self.clients: dict[int, Client] = {}
        self.recorder: Recorder | None = None
        self._stopping: LoopRequest | None = None  # a recording being closed, in its own thread
        self.last_recording: dict[str, Any] = {}
        self.requests = 0
        self.errors = 0
        self.auth_failures = 0
        self.tcp_port = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._allowed_gid = grp.getgrnam(cfg.api.group).gr_gid if cfg.api.group else None
        # while a profile's recording runs: the engine's profiles_done count when it started
        self._record_profile_from: int | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._woken = False
        self._serving_estops = False  # inside _serve_estops (it is not re-entered)
        self.selector.register(self._wake_r, selectors.EVENT_READ, "wake")
        self.selector.register(link.sock, selectors.EVENT_READ, "link")
        # every telemetry record passes here once: subscribers, the profile metrics, loop timing
        self._follow = link.telemetry.cursor(from_now=True)
        self._fresh: list[tuple[Any, ...]] = []
        self.telemetry_lost = 0
        self._lateness = np.zeros(TIMING_WINDOW)
        self._work = np.zeros(TIMING_WINDOW)
        self._timed = 0
        self._metrics: ProfileMetrics | None = None
        self.last_profile: dict[str, Any] | None = None
        self.limited_clients = 0
        self._tcp: socket.socket | None = None
        if cfg.api.tcp_port:
            self._tcp = self._listen_tcp(cfg.api.tcp_port)
        self._listener = self._listen()

    # -- set-up ------------------------------------------------------------------------------

    def _listen(self) -> socket.socket:
        path = Path(self.path)
        path.parent.mkdir(parents=True, exist_ok=True)
        claim_socket_path(str(path))  # a stale socket goes; anything else there is refused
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
        self.selector.register(sock, selectors.EVENT_READ, "unix")
        log.info("API listening on %s (mode 0660)", path)
        return sock

    def _listen_tcp(self, port: int) -> socket.socket:
        """Loopback-only TCP listener (the token was checked in __init__)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((LOOPBACK_HOST, port))
        except OSError as exc:
            sock.close()
            raise SeaError(f"cannot listen on {LOOPBACK_HOST}:{port}: {exc.strerror}") from exc
        sock.listen(16)
        sock.setblocking(False)
        self.tcp_port = sock.getsockname()[1]
        self.selector.register(sock, selectors.EVENT_READ, "tcp")
        log.info("API also on tcp %s:%d (loopback only, token required)", LOOPBACK_HOST, self.tcp_port)
        return sock

    def start(self) -> None:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve, name="sea-api", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop serving, close every client and remove the socket file."""
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._stopping is not None:
            self._stopping.done.wait(30.0)
        if self.recorder is not None:
            self.recorder.stop()
            self.recorder = None
        for c in list(self.clients.values()):
            self._close(c)
        for lsock in (self._listener, self._tcp):
            if lsock is None:
                continue
            with contextlib.suppress(OSError, KeyError, ValueError):
                self.selector.unregister(lsock)
            lsock.close()
        with contextlib.suppress(FileNotFoundError):
            Path(self.path).unlink()
        with contextlib.suppress(OSError, KeyError, ValueError):
            self.selector.unregister(self._wake_r)
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.selector.close()

    # -- the server loop -----------------------------------------------------------------------

    def _wake(self) -> None:
        """Wake the server thread (called from the loop thread when it served a request)."""
        if not self._woken:
            self._woken = True
            with contextlib.suppress(BlockingIOError, OSError):
                os.write(self._wake_w, b"\0")

    def serve(self) -> None:
        """Multiplex clients until stopped; a bug in one turn is logged, never fatal to the API."""
        busy: list[Client] = []
        if self.loop is not None and self.loop_guard_s > 0.0:
            set_timer_slack(GIVE_WAY_TIMER_SLACK_NS)  # give_way sleeps to a cycle's end
        while not self._stop.is_set():
            try:
                busy = self.turn(busy)
            except Exception:
                log.exception("API: internal error in the server loop")
                time.sleep(0.01)
                busy = []

    def turn(self, busy: list[Client]) -> list[Client]:
        """One turn of the server (`serve` runs them back to back; a test may step them): socket
        events, left-over lines of the `busy` clients, answers from the loop, telemetry; returns
        the clients with lines left for the next turn."""
        events = self.selector.select(timeout=0.0 if busy else self._idle_wait())
        # an e-stop is answered before any other client's work of this turn
        events.sort(key=lambda ev: not _asks_estop(ev[0].data))
        for key, mask in events:
            self._give_way()
            if key.data == "wake":
                self._woken = False
                with contextlib.suppress(BlockingIOError, OSError):
                    os.read(self._wake_r, 4096)
                continue
            if key.data == "link":
                self.link.pump()
                continue
            if key.data in ("unix", "tcp"):
                self._accept(key.fileobj, key.data)  # type: ignore[arg-type]
                continue
            client: Client = key.data
            if mask & selectors.EVENT_READ:
                self._read(client)
            if mask & selectors.EVENT_WRITE and not client.closing:
                self._flush(client)
        for client in busy:  # lines left over from the last turn (fairness budget)
            if not client.closing:
                self._process_lines(client)
        busy = [c for c in self.clients.values() if self._has_lines(c)]
        self._give_way()
        self.link.heartbeat()
        self._follow_telemetry()
        self._complete_pending()
        self._push_telemetry()
        if self.recorder is not None and self._stopping is None:
            self._maybe_stop_profile_recording()
        return busy

    def _idle_wait(self) -> float:
        """How long a turn may wait for a socket: short while telemetry flows to a subscriber,
        longer otherwise (the loop's answers and every client wake the selector themselves;
        this only paces heartbeats and timeouts, and an idle service costs little CPU)."""
        return TELEMETRY_PUSH_S if any(c.cursor for c in self.clients.values()) else IDLE_WAIT_S

    @property
    def tcp_address(self) -> tuple[str, int] | None:
        """Where the TCP listener is bound (host, port), or None without TCP."""
        if self._tcp is None:
            return None
        host, port = self._tcp.getsockname()[:2]
        return str(host), int(port)

    def accept_pending(self) -> None:
        """Let in every connection waiting on the listeners now, and read what they sent."""
        if self._listener is not None:
            self._accept(self._listener, "unix")
        if self._tcp is not None:
            self._accept(self._tcp, "tcp")

    def _accept(self, listener: socket.socket, transport: str) -> None:
        """Let in every connection waiting (at most ACCEPTS_PER_TURN) and read what they sent
        in this very turn, e-stops first: `sea estop` sends as soon as it is connected."""
        fresh: list[Client] = []
        for _ in range(ACCEPTS_PER_TURN):
            try:
                sock, addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                break
            client = self._admit(sock, addr, transport)
            if client is not None:
                fresh.append(client)
        fresh.sort(key=lambda c: not _asks_estop(c))
        for client in fresh:
            if not client.closing:
                self._read(client)

    def _admit(self, sock: socket.socket, addr: Any, transport: str) -> Client | None:
        """A client for a new connection, or None when it was refused (and closed)."""
        if transport == "unix":
            _, uid, gid = peer_credentials(sock)
            if not self._allowed(uid, gid):
                log.warning("API: refused a client with uid %d gid %d", uid, gid)
                self._refuse(sock, "forbidden", "peer credentials not allowed")
                return None
            authed = True
        else:
            uid = -1
            if not ipaddress.ip_address(addr[0]).is_loopback:  # bound to loopback: belt and braces
                self._refuse(sock, "forbidden", "TCP is for loopback clients only")
                return None
            authed = False
        limited = self._over_caps(uid)
        if limited and self._reap_hung_up():
            limited = self._over_caps(uid)
        if limited and self.limited_clients >= RESERVED_SLOTS:
            oldest = next(c for c in self.clients.values() if c.limited)
            self._send(oldest, wire.encode_error(None, "busy", "evicted: a newer connection needs the slot"))
            self._close(oldest)
        sock.setblocking(False)
        client = Client(sock, uid, transport, authed, limited=limited)
        self.limited_clients += limited
        self.clients[sock.fileno()] = client
        self.selector.register(sock, selectors.EVENT_READ, client)
        return client

    def _over_caps(self, uid: int) -> bool:
        """Whether a new connection of `uid` is over `api.max_clients` or the per-uid cap."""
        api = self.cfg.api
        full = len(self.clients) - self.limited_clients >= api.max_clients
        mine = sum(1 for c in self.clients.values() if c.uid == uid and not c.limited)
        return full or mine >= api.max_clients_per_uid

    def _reap_hung_up(self) -> int:
        """Close the connections whose peer is gone but whose end this server has not read yet
        (a process holding many connections was killed just before someone connects): one
        `poll(0)`, only when a cap is reached. A half-closed peer (POLLRDHUP, still reading its
        answers) is kept. Returns how many were closed."""
        poller = select.poll()
        for c in self.clients.values():
            poller.register(c.sock, select.POLLHUP)
        gone = [fd for fd, mask in poller.poll(0) if mask & (select.POLLHUP | select.POLLNVAL)]
        for fd in gone:
            client = self.clients.get(fd)
            if client is not None:
                self._close(client)
        return len(gone)

    def _serve_estops(self) -> None:
        """Before each request of a turn: accept who is waiting and answer every e-stop that
        arrived meanwhile, so an e-stop never waits for the rest of a busy turn (four clients
        flooding `status` made a turn last milliseconds). One `epoll_wait(0)`, and a peek at
        each readable client; not re-entered while an e-stop it found is being answered."""
        if self._serving_estops:
            return
        self._serving_estops = True
        try:
            for key, mask in self.selector.select(timeout=0.0):
                data = key.data
                if data in ("unix", "tcp"):
                    self._accept(key.fileobj, data)  # type: ignore[arg-type]
                elif mask & selectors.EVENT_READ and _asks_estop(data):
                    self._read(data)
        finally:
            self._serving_estops = False

    @staticmethod
    def _refuse(sock: socket.socket, code: str, message: str) -> None:
        with contextlib.suppress(OSError):
            sock.sendall(wire.encode_error(None, code, message))
        sock.close()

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
        self._process_lines(client)

    @staticmethod
    def _has_lines(client: Client) -> bool:
        return (
            client.pending is None
            and not client.closing
            and len(client.outbuf) < OUT_BACKPRESSURE
            and b"\n" in client.inbuf
        )

    def _process_lines(self, client: Client) -> None:
        """Answer the complete lines a client sent, in order, until one is answered later; at
        most LINES_PER_TURN at a time, and none while its unread answers pile up, so one
        client pipelining thousands of requests cannot starve the others (or the loop's GIL)."""
        if len(client.inbuf) > INBUF_MAX:
            self.errors += 1
            client.inbuf.clear()
            self._send(
                client, wire.encode_error(None, "too_many", f"over {INBUF_MAX} bytes of unanswered requests")
            )
            client.closing = True
            self._flush(client)
            self._close(client)
            return
        budget = LINES_PER_TURN
        while (
            client.pending is None
            and not client.closing
            and budget > 0
            and len(client.outbuf) < OUT_BACKPRESSURE
        ):
            budget -= 1
            nl = client.inbuf.find(b"\n")
            if nl < 0:
                if len(client.inbuf) > wire.MAX_LINE_BYTES:
                    self.requests += 1
                    self.errors += 1
                    self._send(client, wire.encode_error(None, "too_large", "request line too long"))
                    client.inbuf.clear()
                    client.closing = True
                    self._flush(client)
                    self._close(client)
                return
            line = bytes(client.inbuf[:nl])
            del client.inbuf[: nl + 1]
            if line.strip():
                self._give_way()
                self._serve_estops()
                reply = self.handle_line(line, client)
                if reply:
                    self._send(client, reply)

    def handle_line(self, line: bytes, client: Client | None = None) -> bytes:
        """Answer one request line (never raises); b"" when the answer comes later."""
        self.requests += 1
        rid: int | None = None
        try:
            rid, op, args = wire.parse_request(line)
            if client is not None and not client.authed and op != "auth":
                raise ApiError("unauthorized", "send auth with the token first")
            if client is not None and client.limited and op not in LIMITED_OPS:
                allowed = ", ".join(sorted(LIMITED_OPS))
                raise ApiError(
                    "busy", f"too many clients (in all or of this user): this connection may only {allowed}"
                )
            result = self._dispatch(op, args, client)
            return wire.encode_reply(rid, result)
        except _Answered:
            return b""
        except _Later as later:
            later.pending.rid = rid
            if client is None:  # no connection to answer on later: wait here (tests, tools)
                return self._wait_here(later.pending)
            client.pending = later.pending
            return b""
        except Exception as exc:
            return self._error_reply(rid, exc)

    def _error_reply(self, rid: int | None, exc: BaseException) -> bytes:
        self.errors += 1
        if isinstance(exc, ApiError):
            return wire.encode_error(rid, exc.code, str(exc).split(": ", 1)[-1])
        if isinstance(exc, ConfigError):
            return wire.encode_error(rid, "bad_profile", str(exc))
        if isinstance(exc, ValueError | TimeoutError):
            return wire.encode_error(rid, "refused", str(exc))
        log.error("API: internal error", exc_info=exc)
        return wire.encode_error(rid, "internal", f"{type(exc).__name__}: {exc}")

    def _wait_here(self, p: Pending) -> bytes:
        while not self._ready(p, time.monotonic()):
            time.sleep(0.001)
        return self._answer(p)

    def _ready(self, p: Pending, now: float) -> bool:
        if p.request is not None:
            return p.request.done.is_set() or now >= p.deadline
        return self._profile_done() or now >= p.deadline

    def _profile_done(self) -> bool:
        """The last profile has ended and its metrics are in (not just its end message)."""
        return self.link.profile_done.is_set() and self._metrics is None

    def _answer(self, p: Pending) -> bytes:
        try:
            if p.wait_profile:
                return wire.encode_reply(p.rid, self._profile_wait_result())
            req = p.request
            assert req is not None
            if not req.done.is_set():
                raise TimeoutError("the control loop did not answer in time")
            if req.error is not None:
                raise req.error
            result = p.then(req.result) if p.then is not None else req.result
            return wire.encode_reply(p.rid, result)
        except Exception as exc:
            if p.on_error is not None:
                p.on_error()
            return self._error_reply(p.rid, exc)

    def _complete_pending(self) -> None:
        now = time.monotonic()
        for client in list(self.clients.values()):
            p = client.pending
            if p is None or not self._ready(p, now):
                continue
            client.pending = None
            self._send(client, self._answer(p))
            if client.sock.fileno() >= 0:
                self._process_lines(client)

    def _loop(
        self,
        op: str,
        *args: Any,
        then: Callable[[Any], Any] | None = None,
        on_error: Callable[[], None] | None = None,
    ) -> Any:
        """Send `op(*args)` to the loop; its answer is sent when the loop has run it."""
        req = self.link.request(op, *args)
        raise _Later(Pending(None, time.monotonic() + ENGINE_REPLY_TIMEOUT_S, req, then, on_error))

    def _profile_wait_result(self) -> dict[str, Any]:
        return {
            "done": self._profile_done(),
            "profiles_done": self.link.profiles_done,
            "last_profile": self.last_profile,
        }

    def _redesign(self, **changes: Any) -> Any:
        """New law coefficients designed here (scipy), handed to the loop as plain numbers."""
        link = self.link
        coeffs = make_law(dataclasses.replace(link.coeffs.params, **changes), previous=link.coeffs)

        def then(result: Any) -> Any:
            link.coeffs = coeffs
            return result

        return self._loop("set_coeffs", coeffs, then=then)

    # -- operations ----------------------------------------------------------------------------

    def _dispatch(self, op: str, args: dict[str, Any], client: Client | None) -> Any:
        lim = self.cfg.limits
        rate_hz = self.link.rate_hz
        if op == "ping":
            return "pong"
        if op == "auth":
            return self._auth(args["token"], client)
        if op == "status":
            # the loop's news already sent (a trip, an e-stop's event) first: a status asked
            # right after an e-stop must show it, not a snapshot from before it
            self.link.pump()
            waiting = self.link.refresh()
            if waiting is None:
                return self.status()
            later = Pending(None, time.monotonic() + ENGINE_REPLY_TIMEOUT_S, waiting, lambda _: self.status())
            raise _Later(later)
        if op in ("enable", "disable", "estop", "clear", "stop_profile"):
            return self._loop(op)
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
            self._refuse_unless_active()
            return self._loop("set_torque", value, hold)
        if op == "run_profile":
            return self._run_profile(args)
        if op == "wait_profile":
            timeout = args.get("timeout", 0.0)
            if self._profile_done() or timeout <= 0:
                return self._profile_wait_result()
            raise _Later(Pending(None, time.monotonic() + timeout, wait_profile=True))
        if op == "set_estimator":
            return self._redesign(estimator=ESTIMATORS[args["estimator"]])
        if op == "set_omega_q":
            hz = args["hz"]
            lo, hi = _bounds("omega_q_hz")
            hi = min(hi, 0.45 * rate_hz)
            if not lo <= hz <= hi:
                raise ApiError(
                    "out_of_range",
                    f"omega_q {hz} Hz outside [{lo:g}, {hi:g}] Hz (the control.omega_q_hz bounds, "
                    f"and below 0.45 x the {rate_hz:.0f} Hz loop rate)",
                )
            return self._redesign(omega_q=2.0 * math.pi * hz)
        if op == "set_gains":
            if not args:
                raise ApiError("bad_args", "set_gains: give kp and/or kd")
            for name, value in args.items():
                lo, hi = _bounds(name)
                if not lo <= value <= hi:
                    raise ApiError(
                        "out_of_range", f"{name} {value} outside the control.{name} bounds [{lo:g}, {hi:g}]"
                    )
            pd = self.link.coeffs.params.pd
            new_pd = type(pd)(**{**_fields(pd), **args})
            return self._redesign(pd=new_pd)
        if op == "subscribe":
            if client is None:
                raise ApiError("bad_request", "subscribe needs a connection")
            return self._subscribe(client, args)
        if op == "unsubscribe":
            if client is not None:
                client.cursor = False
            return "ok"
        if op == "record_start":
            return self._record_start(args.get("name"))
        if op == "record_stop":
            return self._record_stop()
        raise ApiError("unknown_op", op)  # pragma: no cover - parse_request checked it

    def _auth(self, token: str, client: Client | None) -> Any:
        if client is None or client.transport == "unix":
            return "ok"  # Unix clients are authenticated by their peer credentials
        if not token_matches(token, self.cfg.api.token):
            self.auth_failures += 1
            log.warning("API: TCP client gave a wrong token (%d failures)", self.auth_failures)
            self.errors += 1
            self._send(client, wire.encode_error(None, "forbidden", "wrong token"))
            client.closing = True  # one guess per connection
            self._close(client)
            raise _Answered()
        client.authed = True
        return "ok"

    def _refuse_unless_active(self) -> None:
        """Refuse at once what the loop would refuse: a torque command while tripped or inactive
        (the loop checks again when it runs the command; this only answers sooner)."""
        latest = self.link.telemetry.latest()
        if latest is not None:
            trip = int(latest[FIELD_INDEX["trip"]])
            lifecycle = LIFECYCLES[int(latest[FIELD_INDEX["lifecycle"]])]
        else:  # no cycle yet
            snap = self.link.snapshot()
            trip = int(snap.get("trip_code", 0))
            lifecycle = Lifecycle(snap.get("lifecycle", Lifecycle.UNCONFIGURED.value))
        if trip:
            snap = self.link.snapshot()
            if snap.get("trip_code") != trip:
                # the trip is newer than the loop's state held here: answer once the loop has
                # said what tripped (an e-stop then `sea run` at once named no detail)
                req = self.link.request("snapshot")
                deadline = time.monotonic() + ENGINE_REPLY_TIMEOUT_S
                raise _Later(Pending(None, deadline, req, lambda fresh: _refuse_tripped(trip, fresh)))
            _refuse_tripped(trip, snap)
        if lifecycle is not Lifecycle.ACTIVE:
            snap = self.link.snapshot()
            why = ""
            if snap.get("drive_state") == DriveState.FAULT.name:  # a fault no trip latched (yet)
                why = f" (the drive reports fault {fault_text(int(snap.get('drive_fault') or 0))})"
            raise ApiError("refused", f"actuator is {lifecycle.value}{why}: enable it first")

    def _run_profile(self, args: dict[str, Any]) -> Any:
        rate_hz = self.link.rate_hz
        source = args.get("source") or "<api>"
        spec = args["profile"]
        max_inject = INJECT_FRACTION_OF_DEFLECTION * self.cfg.limits.deflection_max
        profile = profile_from_mapping(spec, str(source), self.cfg.limits.torque_max, max_inject)
        self._refuse_unless_active()
        if not self._profile_done():
            running = self.link.snapshot().get("profile") or "a profile"
            raise ApiError("busy", f"profile {running} is running: stop it first")
        plan = profile.plan(rate_hz)
        inject = profile.inject_plans(rate_hz)
        metrics = ProfileMetrics(profile.name, profile.spans(rate_hz))
        recording = None
        if args.get("record"):
            recording = self._record_start(
                f"{_safe(profile.name)}-{_stamp()}",
                profile=profile.name,
                more={"profile_spec": spec, "profile_source": str(source)},
            )
            self._record_profile_from = self.link.profiles_done

        def then(result: Any) -> Any:
            return {
                "started": result,
                "name": profile.name,
                "duration": profile.duration,
                "cycles": plan.total,
                "recording": recording,
            }

        def on_error() -> None:
            self._metrics = None
            self.link.profile_done.set()
            if recording is not None and self.recorder is not None:
                self._record_profile_from = None
                self._begin_record_stop()

        # in flight from now: its end may come in the same read as the loop's answer
        self.link.profile_done.clear()
        self.link.last_profile_end = None
        self._metrics = metrics
        return self._loop("run_profile", profile.name, plan, inject, then=then, on_error=on_error)

    def _maybe_stop_profile_recording(self) -> None:
        start = self._record_profile_from
        if start is not None and self.link.profiles_done > start and self._metrics is None:  # it ended
            self._record_profile_from = None
            self._begin_record_stop(loop_metrics=self.last_profile)

    def _subscribe(self, client: Client, args: dict[str, Any]) -> Any:
        rate_hz = self.link.rate_hz
        rate = min(args["rate_hz"], self.cfg.api.telemetry_max_hz, rate_hz)
        names = args.get("fields")
        idx: tuple[int, ...] | None = None
        if names is not None:
            unknown = [n for n in names if n not in FIELDS]
            if unknown or not names:
                raise ApiError("bad_args", f"unknown telemetry fields {unknown}; known: {', '.join(FIELDS)}")
            idx = tuple(FIELDS.index(n) for n in names)
        client.cursor = True
        client.subscribed_at = self._follow.position
        client.decimation = max(1, round(rate_hz / rate))
        client.fields = idx
        client.dropped = 0
        return {"fields": list(names or FIELDS), "rate_hz": rate_hz / client.decimation}

    def _record_start(self, name: str | None, profile: str = "", more: dict[str, Any] | None = None) -> Any:
        if self.recorder is not None:
            raise ApiError("busy", f"already recording to {self.recorder.directory}")
        run_name = name or f"run-{_stamp()}"
        directory = run_directory(self.runs_dir, run_name)
        link = self.link
        info = link.info
        params = link.coeffs.params
        major, minor = info.get("protocol_version", (0, 0))
        rec = Recorder(
            directory,
            link.telemetry,
            self.can_ring,
            self.cfg,
            extra_meta={
                "calibration_id": self.calibration_id,
                "protocol_version": f"{major}.{minor}",
                "api_version": wire.VERSION,
                "profile": profile,
                "rate_hz": link.rate_hz,
                "bus": {"interface": info.get("interface"), "channel": info.get("channel")},
                "estimator": Estimator(link.coeffs.estimator).name.lower(),
                "omega_q_hz": params.omega_q / (2 * math.pi),
                "kp": params.pd.kp,
                "kd": params.pd.kd,
                "feedforward": params.pd.feedforward,
                **(more or {}),
            },
            can_format=self.cfg.recording.can_log_format,
            buffer_cycles=self.cfg.recording.buffer_cycles,
            channel=str(info.get("channel", "can0")),
            writer="process",  # formatting in a process of its own: the loop keeps the GIL
        )
        rec.start()
        self.recorder = rec
        if rec.can_format != "none":
            link.request("capture_frames", True)  # the loop copies raw frames only while recording
        return {"directory": str(directory)}

    def _record_stop(self) -> Any:
        """The record_stop op: answered when the recording is closed."""
        if self.recorder is None:
            raise ApiError("not_recording", "no recording in progress")
        req = self._begin_record_stop()
        raise _Later(Pending(None, time.monotonic() + RECORDING_STOP_TIMEOUT_S, req))

    def _begin_record_stop(self, loop_metrics: dict[str, Any] | None = None) -> LoopRequest:
        """Close the recording in a thread of its own (the writer may have seconds of backlog to
        write: no client waits for that but the one asking); its Request is done when closed."""
        assert self.recorder is not None
        req = self._stopping
        if req is None:
            rec = self.recorder
            self._record_profile_from = None
            self.link.request("capture_frames", False)
            req = LoopRequest(0, "record_stop", done=_WakingEvent(self._wake))
            self._stopping = req

            def close(req: LoopRequest = req) -> None:
                try:
                    req.result = rec.stop({"loop_metrics": loop_metrics} if loop_metrics else {})
                    self.last_recording = req.result
                except Exception as exc:  # pragma: no cover - stop() catches its I/O errors
                    req.error = exc
                finally:
                    self.recorder = None
                    self._stopping = None
                    req.done.set()

            threading.Thread(target=close, name="sea-rec-stop", daemon=True).start()
        return req

    _dists: tuple[float, Distribution, Distribution] | None = None

    def _loop_dists(self) -> tuple[Distribution, Distribution]:
        """Lateness and work distributions of the recent cycles, from the telemetry this
        process follows (the loop computes no percentile), recomputed at most every
        LOOP_STATS_MAX_AGE_S: two sorts of 65,536 samples cost milliseconds, and a status flood
        would otherwise keep an e-stop waiting behind them."""
        now = time.monotonic()
        if self._dists is None or now - self._dists[0] > LOOP_STATS_MAX_AGE_S:
            n = min(self._timed, TIMING_WINDOW)
            self._dists = (now, _dist(self._lateness[:n]), _dist(self._work[:n]))
        return self._dists[1], self._dists[2]

    def status(self) -> dict[str, Any]:
        """A snapshot for `sea status` and the dashboard: the loop's state (at most
        SNAPSHOT_MAX_AGE_S old, the lifecycle and trip from this very cycle) and the service's."""
        link = self.link
        loop_state = link.snapshot()
        latest = link.telemetry.latest()
        params = link.coeffs.params
        lim = self.cfg.limits
        # every loop field from one snapshot, so they agree with each other (one cycle's state)
        lifecycle = loop_state.get("lifecycle", Lifecycle.UNCONFIGURED.value)
        trip, trip_code = loop_state.get("trip"), loop_state.get("trip_code", 0)
        out: dict[str, Any] = {
            "lifecycle": lifecycle,
            "actuator_error": loop_state.get("actuator_error", ""),
            "actuator_id": self.cfg.actuator.id,
            "calibration_id": self.calibration_id,
            "enabled": lifecycle == Lifecycle.ACTIVE.value,
            "drive_state": loop_state.get("drive_state"),
            "drive_fault": loop_state.get("drive_fault"),
            "drive_fault_name": fault_name(int(loop_state.get("drive_fault") or 0)),
            "active_limit": loop_state.get("active_limit"),
            "trip": trip,
            "trip_code": trip_code,
            "trip_detail": loop_state.get("trip_detail", "") if trip else "",
            "trip_time": loop_state.get("trip_time") if trip else None,
            "estimator": Estimator(link.coeffs.estimator).name.lower(),
            "omega_q_hz": params.omega_q / (2 * math.pi),
            "kp": params.pd.kp,
            "kd": params.pd.kd,
            "feedforward": params.pd.feedforward,
            "rate_hz": link.rate_hz,
            "cycle": loop_state.get("cycle", 0),
            "time": loop_state.get("time", 0.0),
            "profile": loop_state.get("profile"),
            "profile_progress": loop_state.get("profile_progress"),
            "recording": None
            if self.recorder is None
            else {**self.recorder.summary(), "stopping": self._stopping is not None},
            "last_recording": self.last_recording or None,
            "directories": {"recordings": str(self.runs_dir)},
            "torque_sensor": loop_state.get("torque_sensor"),
            "events": loop_state.get("events", []),
            "frames": loop_state.get("frames", {}),
            "bus": {
                **loop_state.get("bus", {}),
                "bitrate": self.cfg.bus.bitrate,
                "node_ids": {
                    "drive": self.cfg.bus.node_ids.drive,
                    "spring": self.cfg.bus.node_ids.spring,
                    "tsensor": self.cfg.bus.node_ids.tsensor,
                },
            },
            "limits": {
                "torque_max": lim.torque_max,
                "torque_slew": lim.torque_slew,
                "deflection_max": lim.deflection_max,
                "motor_velocity_max_motor": lim.motor_velocity_max_motor,
                "sample_age_max": lim.sample_age_max,
                "sensor_disagreement_max": lim.sensor_disagreement_max,
            },
            "last_profile": self.last_profile,
            "api": {
                "version": wire.VERSION,
                "clients": len(self.clients),
                "limited_clients": self.limited_clients,
                "requests": self.requests,
                "errors": self.errors,
                "auth_failures": self.auth_failures,
                "tcp_port": self.tcp_port or None,
                "loop_guard_us": self.loop_guard_s * 1e6 if self.loop is not None else 0.0,
                "gave_way_s": self.gave_way_s,
                "subscribers": [
                    {"transport": c.transport, "rate_hz": link.rate_hz / c.decimation, "dropped": c.dropped}
                    for c in self.clients.values()
                    if c.cursor
                ],
            },
            "processes": self.processes(),
            "ring": {
                "size": link.telemetry.size,
                "written": link.telemetry.count,
                "dropped": self.telemetry_lost,
                "can_size": link.can_ring.ring.size,
            },
            "service": loop_state.get("service", {}),
            "limits_in_force": self.limits_in_force,
        }
        counters = loop_state.get("loop", {})
        lat, work = self._loop_dists()
        out["loop"] = {
            "lateness_us": {"p50": lat.p50_us, "p99": lat.p99_us, "p999": lat.p999_us, "max": lat.max_us},
            "work_us": {"p50": work.p50_us, "p99": work.p99_us, "p999": work.p999_us, "max": work.max_us},
            "read_ahead_us_last": counters.get("read_ahead_us_last"),
            "overruns": counters.get("overruns", 0),
            "missed": counters.get("missed", 0),
            "miss_rate": counters.get("miss_rate", 0.0),
            "cycles": counters.get("cycles", 0),
        }
        if latest is not None:
            out["telemetry"] = dict(zip(FIELDS, latest, strict=True))
        return out

    _procs: tuple[float, dict[str, Any]] | None = None

    def processes(self) -> dict[str, Any]:
        """Each process of the daemon: pid, resident memory, alive (at most PROCESSES_MAX_AGE_S
        old; a loop that dies closes the link at once, which status shows as `service` news)."""
        now = time.monotonic()
        if self._procs is None or now - self._procs[0] > PROCESSES_MAX_AGE_S:
            self._procs = (now, self._read_processes())
        return self._procs[1]

    def _read_processes(self) -> dict[str, Any]:
        loop_pid = int(self.link.info.get("pid", 0))
        own = os.getpid()
        out = {"service": _process(own)}
        out["loop"] = _process(loop_pid) if loop_pid else {"pid": None, "alive": False, "rss_mib": None}
        out["loop"]["separate"] = loop_pid != own
        return out

    # -- following the loop's telemetry ---------------------------------------------------------

    def _follow_telemetry(self) -> None:
        """Read what the loop wrote since the last turn, once for everyone: loop timing and the
        running profile's metrics here, the subscribers' batches in `_push_telemetry`."""
        cur = self._follow
        lost = cur.lost
        fresh = cur.read()
        if cur.lost != lost:
            self.telemetry_lost += cur.lost - lost
            for c in self.clients.values():
                if c.cursor:
                    c.dropped += (cur.lost - lost) // c.decimation
        metrics = self._metrics
        i_late, i_work = FIELD_INDEX["lateness_us"], FIELD_INDEX["work_us"]
        for r in fresh:
            j = self._timed % TIMING_WINDOW
            self._lateness[j] = r[i_late] * 1e-6
            self._work[j] = r[i_work] * 1e-6
            self._timed += 1
            if metrics is not None:
                metrics.update_record(r)
        if any(c.cursor for c in self.clients.values()):
            self._fresh.extend(fresh)
        self._finish_profile()

    def _finish_profile(self) -> None:
        """The loop said the profile ended: once its last cycle has been read, close the metrics."""
        end = self.link.last_profile_end
        if self._metrics is None or end is None or not self.link.profile_done.is_set():
            return
        how_info, end_cycle = end
        if self._follow.position < end_cycle:
            return  # its last records are still to come
        how = (how_info or {}).get("how", "finished")
        result = self._metrics.result(how, self.link.rate_hz)
        result["cycles"] = (how_info or {}).get("cycles")
        self.last_profile = result
        self._metrics = None
        self._wake()

    # -- output ----------------------------------------------------------------------------------

    def _give_way(self) -> None:
        """Before a stretch of Python work: wait while a loop thread of this process is about to
        wake or in its cycle (thread mode only; a loop process shares no GIL with us)."""
        if self.loop is not None and self.loop_guard_s > 0.0:
            self.gave_way_s += self.loop.give_way(self.loop_guard_s)

    def _push_telemetry(self) -> None:
        """Batches to subscribers at most every TELEMETRY_PUSH_S: each distinct (fields,
        decimation) encoded once per batch, and nothing encoded for a client not reading."""
        fresh = self._fresh
        now = time.monotonic()
        subs = [c for c in self.clients.values() if c.cursor and not c.closing]
        if not fresh or not subs:
            self._fresh = []
            return
        if all(now - c.pushed_at < TELEMETRY_PUSH_S for c in subs) and len(fresh) < TELEMETRY_BATCH_MAX:
            return  # keep them for the next push
        self._fresh = []
        self._give_way()
        encoded: dict[tuple[tuple[int, ...] | None, int, int], tuple[bytes, int]] = {}
        first = self._follow.position - len(fresh)  # ring number of fresh[0]
        i_cycle = FIELD_INDEX["cycle"]
        for client in subs:
            start = max(0, client.subscribed_at - first)
            if start >= len(fresh):
                continue
            key = (client.fields, client.decimation, start)
            if key not in encoded:
                picked = [r for r in fresh[start:] if r[i_cycle] % client.decimation == 0]
                if client.fields is not None:
                    idx = client.fields
                    picked = [tuple(r[i] for i in idx) for r in picked]
                encoded[key] = (wire.encode_records(picked), len(picked)) if picked else (b"", 0)
            body, n = encoded[key]
            if not n:
                continue
            if len(client.outbuf) > TELEMETRY_BACKLOG_MAX:
                client.dropped += n  # the client is not reading: drop, never queue
                continue
            client.pushed_at = now
            self._send(client, wire.telemetry_line(body, client.dropped))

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
        client.pending = None
        client.closing = True
        if self.clients.pop(fd, None) is not None and client.limited:
            self.limited_clients -= 1
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.selector.unregister(client.sock)
        client.sock.close()


def _asks_estop(data: Any) -> bool:
    """A client whose unread input may hold an e-stop (peeked, never consumed)."""
    if not isinstance(data, Client):
        return False
    with contextlib.suppress(OSError):
        return b'"estop"' in data.inbuf or b'"estop"' in data.sock.recv(4096, socket.MSG_PEEK)
    return False


def _dist(seconds: np.ndarray[Any, np.dtype[np.float64]]) -> Distribution:
    """Nearest-rank percentiles [us] of a series in seconds."""
    n = int(seconds.size)
    if n == 0:
        return Distribution(0.0, 0.0, 0.0, 0.0, 0)
    v = np.sort(seconds)

    def q(p: float) -> float:
        return float(v[min(n - 1, math.ceil(p * n) - 1)]) * 1e6

    return Distribution(q(0.5), q(0.99), q(0.999), float(v[-1]) * 1e6, n)


def _process(pid: int) -> dict[str, Any]:
    """pid, alive and resident memory [MiB] of a process, from /proc."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as fh:
            fields = dict(line.split(":", 1) for line in fh if ":" in line)
    except OSError:
        return {"pid": pid, "alive": False, "rss_mib": None}
    rss_kib = float(fields.get("VmRSS", "0 kB").split()[0])
    state = fields.get("State", "").strip()
    return {"pid": pid, "alive": not state.startswith("Z"), "rss_mib": rss_kib / 1024.0}


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _bounds(name: str) -> tuple[float, float]:
    """The schema's inclusive range of a `control` key: the API stays within the config's bounds."""
    meta = {f.name: f.metadata for f in dataclasses.fields(ControlConfig)}[name]
    lo = -math.inf if meta["lo"] is None else float(meta["lo"])
    hi = math.inf if meta["hi"] is None else float(meta["hi"])
    return lo, hi


def _safe(name: str) -> str:
    """A profile name made fit for a run folder name."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.") or "profile"
    return cleaned[:60]


def _stamp() -> str:
    now = time.time()
    return time.strftime("%Y%m%d-%H%M%S", time.localtime(now)) + f".{int(now * 1000) % 1000:03d}"


__all__ = ["ApiServer", "TripReason", "default_socket_path", "peer_credentials"]
