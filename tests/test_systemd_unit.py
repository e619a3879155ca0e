"""systemd friendliness: the shipped unit file (package data) and the daemon's readiness notification.

The unit is checked by `systemd-analyze verify` when systemd is installed (any warning fails:
verify itself exits 0 on ignored keys), and always by reading its keys and parsing its
ExecStart with the real `sea` argument parser. The daemon's `sd_notify` is tested against a
datagram socket in tmp_path standing in for systemd's NOTIFY_SOCKET, in-process with the
built-in simulator: READY=1 comes only once the API answers, STOPPING=1 on stop.
"""

from __future__ import annotations

import configparser
import shlex
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from sea_daemon.cli import build_parser
from sea_daemon.client import Client
from sea_daemon.config import load_config
from sea_daemon.paths import DEFAULT_CONFIG, SYSTEMD_UNIT
from sea_daemon.service.app import Daemon, sd_notify

UNIT = SYSTEMD_UNIT


def read_unit(path: Path = UNIT) -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    unit.optionxform = str  # type: ignore[assignment,method-assign]  # systemd keys are case-sensitive
    unit.read(path)
    return unit


def runnable_copy(tmp_path: Path, text: str | None = None) -> Path:
    """The unit with ExecStart pointing at this environment's `sea`, for verify to resolve."""
    sea = Path(sys.executable).parent / "sea"
    src = text if text is not None else UNIT.read_text()
    out = tmp_path / "sea-daemon.service"
    out.write_text(src.replace("/opt/sea-daemon/.venv/bin/sea", str(sea)))
    return out


def verify(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_unit_keys_and_execstart_parse_with_the_cli() -> None:
    """Type=notify, SIGTERM as the stop signal (the daemon's e-stop path), a runtime directory
    for the API socket, real-time limits, and an ExecStart that `sea daemon` accepts."""
    unit = read_unit()
    svc = unit["Service"]
    assert svc["Type"] == "notify" and svc["NotifyAccess"] == "main"
    assert svc["KillSignal"] == "SIGTERM"
    assert svc["Restart"] == "on-failure" and "78" in svc["RestartPreventExitStatus"].split()
    assert svc["LimitRTPRIO"] == "99" and svc["LimitMEMLOCK"] == "infinity"
    assert "AF_CAN" in svc["RestrictAddressFamilies"].split()
    argv = shlex.split(svc["ExecStart"])
    assert argv[0].endswith("/bin/sea")
    args = build_parser().parse_args(argv[1:])
    assert args.command == "daemon" and args.interface == "socketcan" and args.channel == "can0"
    assert args.config.startswith("/etc/sea-daemon/")
    assert Path(args.socket).parent == Path("/run") / svc["RuntimeDirectory"]
    assert unit["Unit"]["BindsTo"] == "sys-subsystem-net-devices-can0.device"
    assert unit["Install"]["WantedBy"] == "multi-user.target"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    """`systemd-analyze verify` prints nothing for the unit, and does complain about a broken copy
    (so that silence means something)."""
    result = verify(runnable_copy(tmp_path))
    assert result.returncode == 0 and not (result.stdout + result.stderr).strip(), result
    broken = tmp_path / "broken"
    broken.mkdir()
    text = UNIT.read_text().replace("Type=notify", "Type=notfy\nNotAKey=1")
    bad = verify(runnable_copy(broken, text))
    assert "notfy" in bad.stderr and "NotAKey" in bad.stderr, bad


@pytest.fixture
def notify_socket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    """A datagram socket standing in for systemd's, named by NOTIFY_SOCKET."""
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(10.0)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    try:
        yield sock
    finally:
        sock.close()


def test_sd_notify_paths(notify_socket: socket.socket, monkeypatch: pytest.MonkeyPatch) -> None:
    """A path socket, an abstract one ('@' prefix), and no NOTIFY_SOCKET at all."""
    assert sd_notify("READY=1")
    assert notify_socket.recv(100) == b"READY=1"
    name = f"sea-test-{id(notify_socket)}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as abstract:
        abstract.bind("\0" + name)
        abstract.settimeout(10.0)
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert sd_notify("STATUS=x")
        assert abstract.recv(100) == b"STATUS=x"
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert not sd_notify("READY=1")


def test_daemon_notifies_ready_and_stopping(notify_socket: socket.socket, tmp_path: Path) -> None:
    """The daemon (built-in simulator, in-process) sends READY=1 after its boards answered and its
    API listens: a client connecting right when READY=1 arrives gets a status; STOPPING=1 on stop."""
    cfg = load_config(
        DEFAULT_CONFIG,
        {
            "loop.rate_hz": 200.0,
            "limits.sample_age_max": 0.02,
            "control.kp": 0.1,
            "control.kd": 0.005,
            "loop.realtime.sched_fifo_priority": 0,
            "loop.realtime.mlockall": False,
            "loop.realtime.spin_us": 0.0,
        },
    )
    api = tmp_path / "api.sock"
    daemon = Daemon(cfg, "virtual", f"sea-notify-{id(tmp_path)}", sim=True, socket_path=str(api))
    try:
        daemon.start()
        assert notify_socket.recv(100) == b"READY=1"
        with Client(str(api)) as c:
            st = c.status()
        assert st["lifecycle"] == "inactive" and st["trip"] is None
    finally:
        daemon.stop()
    assert notify_socket.recv(100) == b"STOPPING=1"
