"""Tests under tests/socketcan need a kernel with SocketCAN and an up vcan0.

Every test collected from this folder is marked ``socketcan``. When the process cannot open
``socket(AF_CAN, SOCK_RAW, CAN_RAW)`` or vcan0 is missing or down, each test is skipped with
the reason. Inside the QEMU guest (``tools/vm/run.sh`` sets ``SEA_VM_GUEST=1``), or with
``SEA_REQUIRE_VCAN=1``, a missing vcan0 fails the tests instead, so a broken guest cannot pass
by skipping everything.
"""

from __future__ import annotations

import errno
import os
import socket
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
CHANNEL = "vcan0"
GUEST_HINT = "run inside the guest: bash tools/vm/run.sh -- .venv/bin/python -m pytest ..."
IFF_UP = 0x1


@cache
def vcan_unavailable_reason(channel: str = CHANNEL) -> str | None:
    """Why SocketCAN on ``channel`` cannot be used here, or None when it can."""
    af_can = getattr(socket, "AF_CAN", None)
    can_raw = getattr(socket, "CAN_RAW", None)
    if af_can is None or can_raw is None:
        return f"this Python has no socket.AF_CAN/CAN_RAW: {GUEST_HINT}"
    try:
        sock = socket.socket(af_can, socket.SOCK_RAW, can_raw)
    except OSError as exc:
        if exc.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
            return f"no SocketCAN in this kernel ({exc.strerror}): {GUEST_HINT}"
        return f"cannot open a CAN_RAW socket ({exc}): {GUEST_HINT}"
    with sock:
        flags_file = Path("/sys/class/net") / channel / "flags"
        if not flags_file.exists():
            return (
                f"{channel} does not exist: `ip link add dev {channel} type vcan && "
                f"ip link set up {channel}`, or {GUEST_HINT}"
            )
        if not int(flags_file.read_text().strip(), 16) & IFF_UP:
            return f"{channel} is down: `ip link set up {channel}`"
        try:
            sock.bind((channel,))
        except OSError as exc:
            return f"cannot bind a CAN_RAW socket to {channel} ({exc})"
    return None


def vcan_required() -> bool:
    return os.environ.get("SEA_VM_GUEST") == "1" or os.environ.get("SEA_REQUIRE_VCAN") == "1"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # This hook sees the whole session's items: mark only the ones from this folder.
    for item in items:
        if HERE in Path(str(item.path)).resolve().parents:
            item.add_marker(pytest.mark.socketcan)


@pytest.fixture(autouse=True)
def _require_vcan() -> Iterator[None]:
    reason = vcan_unavailable_reason()
    if reason is not None:
        if vcan_required():
            pytest.fail(f"vcan required here (SEA_VM_GUEST/SEA_REQUIRE_VCAN) but: {reason}")
        pytest.skip(reason)
    yield


@pytest.fixture
def vcan_channel() -> str:
    """The SocketCAN channel the tests use (vcan0, up)."""
    return CHANNEL


@pytest.fixture(scope="session")
def _bench_session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    # Session fixtures are set up before the autouse skip above: check vcan here too, so that
    # no process is started where the tests skip.
    reason = vcan_unavailable_reason()
    if reason is not None:
        if vcan_required():
            pytest.fail(f"vcan required here (SEA_VM_GUEST/SEA_REQUIRE_VCAN) but: {reason}")
        pytest.skip(reason)
    from socketcan_helpers import Bench, bench_overrides

    folder = tmp_path_factory.mktemp("bench")
    bench = Bench(folder, CHANNEL, bench_overrides(folder))
    try:
        yield bench
    finally:
        bench.close()


@pytest.fixture
def bench(_bench_session: Any, request: pytest.FixtureRequest) -> Iterator[Any]:
    """`sea sim` + `sea daemon` (separate processes) on vcan0, reset to inactive and untripped."""
    _bench_session.ensure()
    yield _bench_session
    rep = getattr(request.node, "rep_call", None)
    if rep is not None and rep.failed:
        print(_bench_session.logs())


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    rep = yield
    if rep.when == "call":
        item.rep_call = rep  # type: ignore[attr-defined]
    return rep
