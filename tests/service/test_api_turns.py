"""The API server's turn, stepped by hand: an e-stop is never left waiting behind the rest of
a busy turn, and a fresh connection's first request is read in the turn that accepts it."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from sea_daemon.config import load_config
from sea_daemon.service.api import ApiServer
from sea_daemon.service.lockstep import Lockstep

PING = b'{"v": 1, "id": 1, "op": "ping"}\n'
ESTOP = b'{"v": 1, "id": 2, "op": "estop"}\n'


@pytest.fixture()
def server(tmp_path: Path) -> Iterator[tuple[ApiServer, list[str]]]:
    """A server not started (no thread: the test runs its turns) and the ops it dispatched."""
    cfg = load_config(overrides={"recording.directory": str(tmp_path / "runs")})
    ls = Lockstep(cfg)
    api = ApiServer(ls.attach_service(), cfg, str(tmp_path / "sea.sock"))
    ops: list[str] = []
    handle = api.handle_line

    def recording(line: bytes, client: Any = None) -> bytes:
        ops.append(json.loads(line)["op"])
        return handle(line, client)

    api.handle_line = recording  # type: ignore[method-assign]
    try:
        yield api, ops
    finally:
        api.stop()
        ls.close()


def _connect(api: ApiServer) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(api.path)
    return s


def _turns(api: ApiServer, n: int) -> None:
    busy: list[Any] = []
    for _ in range(n):
        busy = api.turn(busy)


def test_an_estop_sent_during_a_busy_turn_is_answered_before_the_rest_of_it(
    server: tuple[ApiServer, list[str]],
) -> None:
    api, ops = server
    flood, stopper = _connect(api), _connect(api)
    try:
        _turns(api, 1)  # both accepted
        flood.sendall(PING * 20)  # one client's twenty requests: one long turn
        handle = api.handle_line

        def estop_arrives_mid_turn(line: bytes, client: Any = None) -> bytes:
            if b'"ping"' in line and "ping" not in ops:
                stopper.sendall(ESTOP)  # sent while the server works on the first ping
            return handle(line, client)

        api.handle_line = estop_arrives_mid_turn  # type: ignore[method-assign]
        _turns(api, 1)
        assert "estop" in ops, ops
        assert ops.index("estop") == 1, ops  # right after the ping being answered when it came
        assert ops.count("ping") == 20
    finally:
        flood.close()
        stopper.close()


def test_a_new_connection_is_read_in_the_turn_that_accepts_it(
    server: tuple[ApiServer, list[str]],
) -> None:
    api, ops = server
    s = _connect(api)  # as `sea estop` does: connect, and send at once
    try:
        s.sendall(ESTOP)
        _turns(api, 1)
        assert ops == ["estop"]
    finally:
        s.close()


def test_an_estop_in_a_turn_of_many_waiting_clients_goes_first(
    server: tuple[ApiServer, list[str]],
) -> None:
    api, ops = server
    clients = [_connect(api) for _ in range(6)]
    try:
        _turns(api, 1)
        for c in clients[:5]:
            c.sendall(PING)
        clients[5].sendall(ESTOP)
        _turns(api, 1)
        assert ops[0] == "estop" and ops.count("ping") == 5, ops
    finally:
        for c in clients:
            c.close()


def test_connections_whose_peer_is_gone_do_not_hold_slots_against_a_new_one(
    server: tuple[ApiServer, list[str]],
) -> None:
    """A process holding every slot of its user is killed and someone connects at once: the
    server has not read the dead connections' ends yet, and must not count them."""
    api, _ = server
    cap = api.cfg.api.max_clients_per_uid
    held = [_connect(api) for _ in range(cap)]
    _turns(api, 1)
    assert sum(not c.limited for c in api.clients.values()) == cap
    for s in held:
        s.close()  # gone: only the server's unread ends remain
    newcomer = _connect(api)
    try:
        api.accept_pending()  # before any turn reads the hang-ups
        assert len(api.clients) == 1
        (client,) = api.clients.values()
        assert not client.limited
    finally:
        newcomer.close()


def test_a_half_closed_client_keeps_its_slot_and_gets_its_answer(
    server: tuple[ApiServer, list[str]],
) -> None:
    """`shutdown(SHUT_WR)` after the request (as `nc -N` does) is not a hang-up."""
    api, _ = server
    cap = api.cfg.api.max_clients_per_uid
    held = [_connect(api) for _ in range(cap - 1)]
    half = _connect(api)
    try:
        _turns(api, 1)
        half.sendall(PING)
        half.shutdown(socket.SHUT_WR)
        extra = _connect(api)
        api.accept_pending()
        assert len(api.clients) == cap + 1  # nobody reaped; the extra one is limited
        _turns(api, 2)
        half.settimeout(5.0)
        assert b'"ok": true' in half.recv(4096)
        extra.close()
    finally:
        for s in [*held, half]:
            s.close()
