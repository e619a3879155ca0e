"""Python client of the daemon's local API: what the CLI, the dashboard and users' scripts use.

from sea_daemon.client import Client
with Client() as sea:
    sea.enable()
    sea.set_torque(2.5, hold=1.0)
    print(sea.status()["telemetry"]["tau_sensor"])

`Client()` connects to the Unix socket ($SEA_SOCKET, else the daemon's default path);
`Client(tcp_port=N, token=...)` to the loopback TCP port when the daemon was configured with one
(the token may also come from $SEA_API_TOKEN, never from the command line, which `ps` shows).
Every request is checked against the shared schema (`service.wire.OPS`) before it is sent.
"""

from __future__ import annotations

import collections
import itertools
import json
import os
import select
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

from sea_daemon.errors import ApiError, SeaError
from sea_daemon.service import wire
from sea_daemon.service.sockpath import default_socket_path

#: Telemetry batches kept while the caller waits for a reply; older ones are dropped.
PENDING_TELEMETRY_MAX = 256


#: What a "no daemon" error suggests: where to start one, or how to name the socket it serves.
NO_DAEMON_HINT = (
    "start one (`sea daemon --sim` runs it on the simulator) or give its socket with --socket or $SEA_SOCKET"
)
NO_DAEMON_HINT_TCP = "start one with api.tcp_port set to this port, or give the right --tcp port"


class DaemonNotRunning(SeaError, ConnectionError):
    """No daemon answers on the socket."""

    exit_code = 69


class Client:
    """A connection to the daemon; every method sends one request and returns its result."""

    def __init__(
        self,
        socket_path: str | None = None,
        timeout: float = 5.0,
        *,
        tcp_port: int | None = None,
        token: str | None = None,
        host: str = "127.0.0.1",
    ) -> None:
        self._ids = itertools.count(1)
        self._buf = b""
        self.pending_telemetry: collections.deque[dict[str, Any]] = collections.deque(
            maxlen=PENDING_TELEMETRY_MAX
        )
        if tcp_port:
            self.path = f"tcp://{host}:{tcp_port}"
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            address: Any = (host, tcp_port)
        else:
            self.path = socket_path or os.environ.get("SEA_SOCKET") or default_socket_path()
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            address = self.path
        self.sock.settimeout(timeout)
        try:
            self.sock.connect(address)
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            self.sock.close()
            hint = NO_DAEMON_HINT_TCP if tcp_port else NO_DAEMON_HINT
            raise DaemonNotRunning(f"no daemon on {self.path} ({exc.strerror}): {hint}") from None
        except PermissionError as exc:
            self.sock.close()
            raise DaemonNotRunning(f"not allowed to connect to {self.path} ({exc.strerror})") from None
        if tcp_port:
            try:
                self.call("auth", token=token if token is not None else os.environ.get("SEA_API_TOKEN", ""))
            except Exception:
                self.sock.close()
                raise

    def close(self) -> None:
        """Close the connection."""
        self.sock.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _line(self) -> dict[str, Any]:
        while b"\n" not in self._buf:
            try:
                chunk = self.sock.recv(1 << 16)
            except TimeoutError:
                raise ApiError("timeout", "the daemon did not answer in time") from None
            except ConnectionResetError:
                chunk = b""
            if not chunk:
                raise DaemonNotRunning("the daemon closed the connection")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        msg: dict[str, Any] = json.loads(line)
        return msg

    def call(self, op: str, **args: Any) -> Any:
        """Send `op` with `args`; return the result or raise ApiError with the daemon's message."""
        if op in wire.OPS:
            wire.check_args(op, args)
        rid = next(self._ids)
        try:
            self.sock.sendall(wire.encode_request(rid, op, args))
        except (BrokenPipeError, ConnectionResetError):
            raise DaemonNotRunning("the daemon closed the connection") from None
        while True:
            msg = self._line()
            if "telemetry" in msg:
                self.pending_telemetry.append(msg)
                continue
            if msg.get("id") not in (rid, None):
                continue
            if msg.get("ok"):
                return msg.get("result")
            err = msg.get("error") or {}
            raise ApiError(str(err.get("code", "error")), str(err.get("message", "")))

    # -- convenience wrappers ----------------------------------------------------------------
    def ping(self) -> float:
        """Round-trip time of one request [s]."""
        t0 = time.perf_counter()
        self.call("ping")
        return time.perf_counter() - t0

    def status(self) -> dict[str, Any]:
        """The daemon's status snapshot."""
        result: dict[str, Any] = self.call("status")
        return result

    def enable(self, wait: float = 0.0) -> Any:
        """Activate the actuator (enable handshake); with `wait` [s], until it is active."""
        result = self.call("enable")
        if wait > 0:
            deadline = time.monotonic() + wait
            while True:
                st = self.status()
                if st["lifecycle"] == "active":
                    break
                if time.monotonic() > deadline or st["lifecycle"] not in ("activating", "inactive"):
                    raise ApiError(
                        "refused", f"not active after {wait} s: {st['lifecycle']} {st['actuator_error']}"
                    )
                time.sleep(0.01)
        return result

    def disable(self) -> Any:
        """Zero torque and disable."""
        return self.call("disable")

    def estop(self) -> Any:
        """Latch an e-stop trip."""
        return self.call("estop")

    def clear(self) -> Any:
        """Clear a latched trip whose condition is gone."""
        return self.call("clear")

    def set_torque(self, value: float, hold: float) -> Any:
        """Hold `value` N m for `hold` s, then zero."""
        return self.call("set_torque", value=value, hold=hold)

    def set_estimator(self, name: str) -> Any:
        """Switch the fed-back estimator (dfm, tfob, kalman), bumpless."""
        return self.call("set_estimator", estimator=name)

    def set_omega_q(self, hz: float) -> Any:
        """Change the Q-filter bandwidth [Hz], bumpless."""
        return self.call("set_omega_q", hz=hz)

    def set_gains(self, **gains: float) -> Any:
        """Change kp and/or kd, bumpless."""
        return self.call("set_gains", **gains)

    def run_profile(self, profile: dict[str, Any], record: bool = False, source: str = "") -> Any:
        """Start a profile (its parsed YAML) inside the daemon."""
        return self.call("run_profile", profile=profile, record=record, source=source)

    def wait_profile(self, timeout: float) -> dict[str, Any]:
        """Wait up to `timeout` s for the running profile to end: {done, profiles_done, last_profile}."""
        result: dict[str, Any] = self.call("wait_profile", timeout=timeout)
        return result

    def run_profile_and_wait(
        self,
        profile: dict[str, Any],
        record: bool = False,
        source: str = "",
        progress: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
        poll: float = 0.2,
    ) -> dict[str, Any]:
        """Run a profile to its end; `progress(started, status)` is called every `poll` s.

        Returns {"started": ..., "status": final status, "metrics": the loop's metrics}.
        """
        started: dict[str, Any] = self.run_profile(profile, record=record, source=source)
        deadline = time.monotonic() + float(started["duration"]) + 10.0
        while True:
            done = self.wait_profile(poll)
            st = self.status()
            if progress is not None:
                progress(started, st)
            if done["done"] or st["profile"] is None:
                break
            if time.monotonic() > deadline:
                raise ApiError("timeout", "the profile did not end in time")
        # a profile recording stops right after the profile: wait for its summary
        if started.get("recording"):
            end = time.monotonic() + 30.0
            while st.get("recording") is not None and time.monotonic() < end:
                time.sleep(0.02)
                st = self.status()
        return {"started": started, "status": st, "metrics": st.get("last_profile")}

    def record_start(self, name: str | None = None) -> dict[str, Any]:
        """Start recording every cycle (and the raw CAN traffic) to a run folder."""
        result: dict[str, Any] = self.call("record_start", **({"name": name} if name else {}))
        return result

    def record_stop(self) -> dict[str, Any]:
        """Stop recording; returns what was written and lost."""
        result: dict[str, Any] = self.call("record_stop")
        return result

    def subscribe(self, rate_hz: float, fields: list[str] | None = None) -> Any:
        """Subscribe to telemetry at `rate_hz`; batches then arrive for `poll_telemetry`."""
        args: dict[str, Any] = {"rate_hz": rate_hz}
        if fields is not None:
            args["fields"] = fields
        return self.call("subscribe", **args)

    def poll_telemetry(self, timeout: float = 0.0) -> list[dict[str, Any]]:
        """The telemetry batches that arrived since the last call, waiting at most `timeout` s:
        for an event loop (the dashboard) that must not block in `telemetry()`."""
        ready = select.select([self.sock], [], [], timeout)[0]
        while ready:
            try:
                chunk = self.sock.recv(1 << 16)
            except ConnectionResetError:
                chunk = b""
            if not chunk:
                raise DaemonNotRunning("the daemon closed the connection")
            self._buf += chunk
            ready = select.select([self.sock], [], [], 0.0)[0]
        batches = list(self.pending_telemetry)  # those that arrived while a request waited
        self.pending_telemetry.clear()
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            msg = json.loads(line)
            if "telemetry" in msg:
                batches.append(msg)
        return batches

    def telemetry(self, rate_hz: float, fields: list[str] | None = None) -> Iterator[dict[str, Any]]:
        """Subscribe and yield telemetry batches `{"telemetry": [...], "dropped": n}`."""
        args: dict[str, Any] = {"rate_hz": rate_hz}
        if fields is not None:
            args["fields"] = fields
        self.call("subscribe", **args)
        while True:
            if self.pending_telemetry:
                yield self.pending_telemetry.popleft()
                continue
            msg = self._line()
            if "telemetry" in msg:
                yield msg
