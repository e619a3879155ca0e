"""Python client of the daemon's local API: what the CLI, the dashboard and users' scripts use.

from sea_daemon.client import Client
with Client() as sea:
    sea.enable()
    sea.set_torque(2.5, hold=1.0)
    print(sea.status()["telemetry"]["tau_sensor"])
"""

from __future__ import annotations

import itertools
import json
import socket
from collections.abc import Iterator
from typing import Any

from sea_daemon.errors import ApiError, SeaError
from sea_daemon.service import wire
from sea_daemon.service.api import default_socket_path


class DaemonNotRunning(SeaError, ConnectionError):
    """No daemon answers on the socket."""

    exit_code = 69


class Client:
    """A connection to the daemon; every method sends one request and returns its result."""

    def __init__(self, socket_path: str | None = None, timeout: float = 5.0) -> None:
        self.path = socket_path or default_socket_path()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        try:
            self.sock.connect(self.path)
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            self.sock.close()
            raise DaemonNotRunning(f"no daemon on {self.path} ({exc.strerror})") from None
        self._ids = itertools.count(1)
        self._buf = b""
        self.pending_telemetry: list[dict[str, Any]] = []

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
            if not chunk:
                raise DaemonNotRunning("the daemon closed the connection")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        msg: dict[str, Any] = json.loads(line)
        return msg

    def call(self, op: str, **args: Any) -> Any:
        """Send `op` with `args`; return the result or raise ApiError with the daemon's message."""
        wire.check_args(op, args) if op in wire.OPS else None
        rid = next(self._ids)
        self.sock.sendall(wire.encode_request(rid, op, args))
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
    def status(self) -> dict[str, Any]:
        """The daemon's status snapshot."""
        result: dict[str, Any] = self.call("status")
        return result

    def enable(self) -> Any:
        """Activate the actuator (enable handshake)."""
        return self.call("enable")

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

    def run_profile(self, profile: dict[str, Any], record: bool = False, source: str = "") -> Any:
        """Start a profile (its parsed YAML) inside the daemon."""
        return self.call("run_profile", profile=profile, record=record, source=source)

    def telemetry(self, rate_hz: float, fields: list[str] | None = None) -> Iterator[dict[str, Any]]:
        """Subscribe and yield telemetry batches `{"telemetry": [...], "dropped": n}`."""
        args: dict[str, Any] = {"rate_hz": rate_hz}
        if fields is not None:
            args["fields"] = fields
        self.call("subscribe", **args)
        while True:
            if self.pending_telemetry:
                yield self.pending_telemetry.pop(0)
                continue
            msg = self._line()
            if "telemetry" in msg:
                yield msg
