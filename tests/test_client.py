"""The Python client against a scripted fake daemon: schema checks, id matching, errors, telemetry."""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from sea_daemon.client import PENDING_TELEMETRY_MAX, Client, DaemonNotRunning
from sea_daemon.errors import ApiError

Handler = Callable[[dict[str, Any], socket.socket], None]


class FakeDaemon:
    """A Unix-socket server that answers each request line with `handler(request, conn)`."""

    def __init__(self, path: Path, handler: Handler) -> None:
        self.path = str(path)
        self.handler = handler
        self.received: list[dict[str, Any]] = []
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(self.path)
        self.sock.listen(1)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn, conn.makefile("rb") as f:
            for line in f:
                req = json.loads(line)
                self.received.append(req)
                self.handler(req, conn)

    def close(self) -> None:
        self.sock.close()


def _send(conn: socket.socket, msg: dict[str, Any]) -> None:
    conn.sendall(json.dumps(msg).encode() + b"\n")


@pytest.fixture
def fake(tmp_path: Path) -> Iterator[Callable[[Handler], FakeDaemon]]:
    made: list[FakeDaemon] = []

    def make(handler: Handler) -> FakeDaemon:
        made.append(FakeDaemon(tmp_path / "fake.sock", handler))
        return made[-1]

    yield make
    for f in made:
        f.close()


def test_replies_are_matched_by_id_and_telemetry_is_kept_aside(fake: Any) -> None:
    def handler(req: dict[str, Any], conn: socket.socket) -> None:
        _send(conn, {"v": 1, "id": 999, "ok": True, "result": "someone else's"})
        for i in range(PENDING_TELEMETRY_MAX + 10):
            _send(conn, {"v": 1, "telemetry": [[i]], "dropped": 0})
        _send(conn, {"v": 1, "id": req["id"], "ok": True, "result": {"lifecycle": "inactive"}})

    d = fake(handler)
    with Client(d.path) as c:
        assert c.status() == {"lifecycle": "inactive"}
        assert len(c.pending_telemetry) == PENDING_TELEMETRY_MAX  # bounded: the oldest went
        assert c.pending_telemetry[-1]["telemetry"] == [[PENDING_TELEMETRY_MAX + 9]]
    assert d.received[0]["v"] == 1 and d.received[0]["op"] == "status"


def test_daemon_errors_become_api_errors(fake: Any) -> None:
    def handler(req: dict[str, Any], conn: socket.socket) -> None:
        err = {"code": "out_of_range", "message": "|25.0| N m exceeds limits.torque_max 20 N m"}
        _send(conn, {"v": 1, "id": req["id"], "ok": False, "error": err})

    with Client(fake(handler).path) as c, pytest.raises(ApiError, match="exceeds limits.torque_max") as info:
        c.set_torque(5.0, hold=1.0)
    assert info.value.code == "out_of_range"


def test_bad_arguments_are_refused_before_anything_is_sent(fake: Any) -> None:
    d = fake(lambda req, conn: _send(conn, {"v": 1, "id": req["id"], "ok": True, "result": "ok"}))
    with Client(d.path) as c:
        with pytest.raises(ApiError, match="hold: -1.0 is below 0.0"):
            c.set_torque(1.0, hold=-1.0)
        with pytest.raises(ApiError, match="'magic' is not one of dfm, tfob, kalman"):
            c.set_estimator("magic")
        with pytest.raises(ApiError, match="unknown argument 'ki'"):
            c.set_gains(ki=1.0)
        assert c.call("ping") == "ok"
    assert [r["op"] for r in d.received] == ["ping"]


def test_a_daemon_that_goes_away_or_hangs(fake: Any, tmp_path: Path) -> None:
    d = fake(lambda req, conn: conn.shutdown(socket.SHUT_RDWR))
    with Client(d.path) as c, pytest.raises(DaemonNotRunning, match="closed the connection"):
        c.status()
    silent = FakeDaemon(tmp_path / "silent.sock", lambda req, conn: None)
    try:
        with Client(silent.path, timeout=0.2) as c, pytest.raises(ApiError, match="did not answer in time"):
            c.status()
    finally:
        silent.close()


def test_the_socket_path_comes_from_the_environment(fake: Any, monkeypatch: Any) -> None:
    d = fake(lambda req, conn: _send(conn, {"v": 1, "id": req["id"], "ok": True, "result": "pong"}))
    monkeypatch.setenv("SEA_SOCKET", d.path)
    with Client() as c:
        assert c.path == d.path and c.call("ping") == "pong"


def test_no_daemon(tmp_path: Path) -> None:
    with pytest.raises(DaemonNotRunning, match="no daemon on") as info:
        Client(str(tmp_path / "none.sock"))
    assert info.value.exit_code == 69
