"""The daemon with its simulated SEA in-process, driven through the Unix-socket API."""

from __future__ import annotations

import json
import os
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sea_daemon.client import Client, DaemonNotRunning
from sea_daemon.config import load_config
from sea_daemon.errors import ApiError
from sea_daemon.service.app import Daemon


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    tmp = tmp_path_factory.mktemp("api")
    # soft real-time machine (stalls of tens of ms): lenient age limit, slower loop
    cfg = load_config(
        overrides={
            "loop.rate_hz": 500,
            # DFM: the in-process simulator shares the GIL with the loop, and the jitter that
            # brings makes TFOB-PD at 5 Hz oscillate (see issue 5); these tests are about the API
            "control.estimator": "dfm",
            "limits.sample_age_max": 0.2,
            "limits.stuck_counter_cycles": 100,
            "limits.overrun_consecutive_max": 1000,
            "drive.watchdog_ms": 250,
            "loop.realtime.sched_fifo_priority": 0,
            "loop.realtime.mlockall": False,
            "recording.directory": str(tmp / "runs"),
        }
    )
    dut = Daemon(cfg, "virtual", f"sea-api-test-{os.getpid()}", sim=True, socket_path=str(tmp / "sea.sock"))
    dut.start()
    yield dut
    dut.stop()


def _client(d: Daemon) -> Client:
    assert d.api is not None
    return Client(d.api.path)


def test_socket_is_private(daemon: Daemon) -> None:
    assert daemon.api is not None
    mode = stat.S_IMODE(os.stat(daemon.api.path).st_mode)
    assert mode == 0o660


def test_status_enable_torque_disable(daemon: Daemon) -> None:
    with _client(daemon) as c:
        st = c.status()
        assert st["lifecycle"] == "inactive" and st["estimator"] == "dfm"
        c.enable()
        deadline = time.monotonic() + 2
        while c.status()["lifecycle"] != "active" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert c.status()["lifecycle"] == "active"
        c.set_torque(2.0, hold=0.5)
        time.sleep(0.3)
        assert c.status()["telemetry"]["tau_ref"] == 2.0
        time.sleep(0.4)
        assert c.status()["telemetry"]["tau_ref"] == 0.0  # hold expired: zero, not the last value
        c.disable()
        assert c.status()["lifecycle"] == "inactive"


@pytest.mark.parametrize(
    ("line", "code"),
    [
        (b"not json\n", "bad_json"),
        (b'{"v": 1, "id": 1, "op": "fly"}\n', "unknown_op"),
        (b'{"v": 9, "id": 1, "op": "status"}\n', "bad_version"),
        (b'{"v": 1, "id": 1, "op": "set_torque", "args": {"value": "x", "hold": 1}}\n', "bad_args"),
        (
            b'{"v": 1, "id": 1, "op": "set_torque", "args": {"value": 99, "hold": 1}}\n',
            "out_of_range",
        ),
        (b'{"v": 1, "id": 1, "op": "set_omega_q", "args": {"hz": 400}}\n', "out_of_range"),
        (b'{"v": 1, "id": 1, "op": "record_start", "args": {"name": "../../etc"}}\n', "bad_args"),
        (b"\xff\xfe\n", "bad_encoding"),
    ],
)
def test_bad_requests_are_rejected_and_change_nothing(daemon: Daemon, line: bytes, code: str) -> None:
    assert daemon.api is not None
    before = Client(daemon.api.path).status()
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(2)
        s.connect(daemon.api.path)
        s.sendall(line)
        reply = json.loads(s.makefile().readline())
    assert reply["ok"] is False and reply["error"]["code"] == code, reply
    assert reply["error"]["message"]
    after = Client(daemon.api.path).status()
    for key in ("lifecycle", "estimator", "omega_q_hz", "kp", "kd", "trip", "recording"):
        assert after[key] == before[key]


def test_oversized_request_is_refused(daemon: Daemon) -> None:
    assert daemon.api is not None
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(2)
        s.connect(daemon.api.path)
        s.sendall(b"x" * 70_000)
        reply = json.loads(s.makefile().readline())
    assert reply["error"]["code"] == "too_large"


def test_estop_then_clear(daemon: Daemon) -> None:
    with _client(daemon) as c:
        c.estop()
        st = c.status()
        assert st["trip"] == "ESTOP" and st["lifecycle"] != "active"
        with pytest.raises(ApiError, match="latched"):
            c.enable()
        c.clear()
        assert c.status()["trip"] is None


def test_set_estimator_and_omega_q(daemon: Daemon) -> None:
    with _client(daemon) as c:
        c.call("set_estimator", estimator="kalman")
        c.call("set_omega_q", hz=2.0)
        st = c.status()
        assert st["estimator"] == "kalman" and st["omega_q_hz"] == pytest.approx(2.0)
        c.call("set_estimator", estimator="dfm")


def test_telemetry_subscription_and_a_client_that_stops_reading(daemon: Daemon) -> None:
    assert daemon.api is not None
    with _client(daemon) as c:
        batches = c.telemetry(rate_hz=100, fields=["t", "tau_ref", "lateness_us"])
        first = next(batches)
        assert len(first["telemetry"][0]) == 3
    # a subscriber that never reads: the loop goes on, its drops are counted
    lazy = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    lazy.connect(daemon.api.path)
    lazy.sendall(b'{"v": 1, "id": 1, "op": "subscribe", "args": {"rate_hz": 500}}\n')
    cycles = daemon.engine.cycle_count if daemon.engine else 0
    time.sleep(3.0)  # enough to fill the kernel's socket buffers and the server's backlog
    assert daemon.engine is not None and daemon.engine.cycle_count - cycles > 400
    lazy_client = [cl for cl in daemon.api.clients.values() if cl.cursor is not None]
    assert any(cl.dropped > 0 for cl in lazy_client)
    lazy.close()


def test_recording_writes_loadable_telemetry(daemon: Daemon, tmp_path: Path) -> None:
    import numpy as np

    with _client(daemon) as c:
        rec = c.call("record_start", name="t1")
        time.sleep(0.5)
        summary = c.call("record_stop")
    data = np.genfromtxt(Path(rec["directory"]) / "telemetry.csv", delimiter=",", names=True)
    assert data.size == summary["rows"] > 20 and summary["lost"] == 0
    assert np.all(np.diff(data["cycle"]) == 1)
    meta = json.loads((Path(rec["directory"]) / "meta.json").read_text())
    assert meta["complete"] and meta["config"]["actuator"]["spring_stiffness"] == 4950


def test_no_daemon_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DaemonNotRunning, match="no daemon"):
        Client(str(tmp_path / "none.sock"))
