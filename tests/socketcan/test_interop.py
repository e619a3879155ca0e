"""Interop with tools no one here wrote: can-utils' candump/cansend and the cantools CLI.

The daemon and `sea sim` run as separate processes on vcan0 (see test_two_process for the
emulated guest's lowered rate). candump captures the live traffic, `cantools decode` decodes it
with firmware_protocol/sea.dbc and must agree with the project's own codec on every frame;
cansend injects malformed frames and e-stops, and the daemon must react as PROTOCOL.md says
(section 10: malformed frames ignored and counted; section 9: ESTOP latches a trip).
"""

from __future__ import annotations

import itertools
import math
import re
from functools import partial
from pathlib import Path
from typing import Any

import pytest
from socketcan_helpers import (
    SLOW,
    Bench,
    DaemonProc,
    candump,
    cansend,
    cantools_decode,
    enable,
    hold_torque,
    need_tools,
    tripped,
    wait_for,
)

from sea_daemon.errors import ApiError
from sea_daemon.protocol.codec import load_codec
from sea_daemon.protocol.messages import SIGNAL_ENUMS

DECODED = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-F]+)#([0-9A-F]*) :: (\w+)\((.*)\)$")
CYCLE = ("DRIVE_CMD", "SYNC", "MOTOR_FB", "SPRING_FB", "TORQUE_FB")


def snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])([A-Z])", r"_\1", name).lower()


def parse_signals(body: str) -> dict[str, str]:
    """`Sig: value unit, ...` of cantools' single-line output -> {Sig: value}."""
    out = {}
    for part in body.split(", "):
        key, _, value = part.partition(": ")
        out[key] = value.split(" ")[0]
    return out


def agrees(message: str, signal: str, text: str, ours: Any) -> bool:
    """cantools' printed value equals the project codec's decoded value."""
    enum = SIGNAL_ENUMS.get((message, signal))
    if enum is not None and not text.lstrip("-").isdigit():
        return bool(enum(int(ours)).name == text)
    return math.isclose(float(text), float(ours), rel_tol=1e-9, abs_tol=1e-9)


@pytest.fixture
def active(bench: Bench) -> DaemonProc:
    """The bench daemon active, holding 1.5 N m."""
    need_tools("candump", "cansend")
    d = bench.daemon
    assert d is not None
    enable(d)
    hold_torque(d, 1.5)
    return d


def test_candump_capture_decoded_by_cantools_matches_codec(active: DaemonProc, tmp_path: Path) -> None:
    """Every frame candump captured is decoded by `cantools decode` with sea.dbc to the same
    values as the project's codec, and the capture holds complete control cycles (DRIVE_CMD,
    SYNC, then the three feedback frames) with consecutive counters."""
    import time

    log = tmp_path / "capture.log"
    with candump("vcan0", log) as frames:
        time.sleep(0.5 * SLOW)
    assert len(frames) > 20, frames
    lines = cantools_decode(log.read_text())
    assert len(lines) == len(frames), (len(lines), len(frames))
    codec = load_codec()
    names = []
    decoded = []
    for frame, line in zip(frames, lines, strict=True):
        m = DECODED.match(line)
        assert m is not None, f"cantools could not decode: {line}"
        assert int(m[3], 16) == frame.can_id
        name = m[5]
        assert codec.name_of(frame.can_id) == name, line
        ours = codec.decode(frame.can_id, frame.data)
        for signal, text in parse_signals(m[6]).items():
            value = getattr(ours, snake(signal))
            assert agrees(name, signal, text, value), (line, signal, value)
        names.append(name)
        decoded.append(ours)

    # Complete cycles: DRIVE_CMD, SYNC, then MOTOR_FB, SPRING_FB, TORQUE_FB before the next command.
    cycles = []
    i = 0
    while i < len(names):
        if names[i] == "DRIVE_CMD" and i + 1 < len(names) and names[i + 1] == "SYNC":
            j = i + 2
            fb: dict[str, Any] = {}
            while j < len(names) and names[j] != "DRIVE_CMD":
                if names[j] in CYCLE[2:]:
                    fb.setdefault(names[j], decoded[j])
                j += 1
            if len(fb) == 3 and j < len(names):
                cycles.append((decoded[i], decoded[i + 1], fb))
            i = j
        else:
            i += 1
    assert len(cycles) >= 5, f"only {len(cycles)} complete control cycles in {names[:40]}"
    # Over the whole capture: the host never skips a command or a SYNC, and each board answers
    # every SYNC exactly once (Seq +1 per sample), in the order of the SYNCs.
    for name, field in (("DRIVE_CMD", "seq"), ("SYNC", "counter"), *((n, "seq") for n in CYCLE[2:])):
        values = [getattr(m, field) for n, m in zip(names, decoded, strict=True) if n == name]
        modulo = 65536 if name == "SYNC" else 256
        steps = {(b - a) % modulo for a, b in itertools.pairwise(values)}
        assert steps == {1}, (name, values)
    for cmd, _, fb in cycles:
        assert cmd.enable == 1 and cmd.watchdog_ms >= 1
        assert fb["TORQUE_FB"].torque > 0.5  # 1.5 N m held
    print(f"candump: {len(frames)} frames, all decoded by cantools; {len(cycles)} complete cycles")


def _frames(d: DaemonProc) -> dict[str, Any]:
    frames: dict[str, Any] = d.status()["frames"]
    return frames


def test_cansend_malformed_frames_are_counted_and_ignored(active: DaemonProc) -> None:
    """PROTOCOL.md section 10: a known id with the wrong DLC, or a field out of range, is ignored
    and counted (bad_length / bad_value); the loop carries on: no trip, still active, drive
    state not taken from the bad DRIVE_STATUS (State 7 does not exist)."""
    before = _frames(active)
    cansend("vcan0", "182#0102")  # MOTOR_FB: DLC 2 instead of 7
    cansend("vcan0", "282#030000")  # DRIVE_STATUS: DLC 3 instead of 8
    cansend("vcan0", "282#0700000000000000")  # DRIVE_STATUS: State 7 (range 0..4)
    after = wait_for(
        lambda: (
            (f := _frames(active))["bad_length"] >= before["bad_length"] + 2
            and f["bad_value"] >= before["bad_value"] + 1
            and f
        ),
        10.0 * SLOW,
        "malformed frames counted",
        (active.proc,),
    )
    assert after["bad_length"] == before["bad_length"] + 2
    assert after["bad_value"] == before["bad_value"] + 1
    st = active.status()
    assert st["trip"] is None, (st["trip"], st["trip_detail"])
    assert st["lifecycle"] == "active" and st["drive_state"] == "ENABLED"
    assert st["frames"]["last_error"], st["frames"]


@pytest.mark.parametrize(
    ("frame", "malformed"),
    [("001#0901", False), ("001#09", True)],
    ids=["estop-node9-operator", "estop-wrong-dlc"],
)
def test_cansend_estop_trips_the_daemon_and_the_drive(
    active: DaemonProc, frame: str, malformed: bool
) -> None:
    """PROTOCOL.md section 9: an ESTOP (id 0x001, here from an external node 9) latches the
    host's ESTOP trip and puts the drive into FAULT ESTOP; one with the wrong DLC is counted as
    malformed by the host, which trips all the same, and the drive fails safe. Clearing works
    once asked for, and the actuator can be enabled again."""
    before = _frames(active)
    cansend("vcan0", frame)
    st = wait_for(
        partial(tripped, active, drive_fault=True),
        10.0 * SLOW,
        "ESTOP trip",
        (active.proc,),
    )
    assert st["trip"] == "ESTOP", (st["trip"], st["trip_detail"])
    assert st["lifecycle"] == "inactive"
    assert st["drive_fault"] == 7, st  # FaultCode ESTOP
    if malformed:
        assert st["frames"]["bad_length"] == before["bad_length"] + 1
    with active.client() as c:
        with pytest.raises(ApiError):
            c.enable()  # latched until cleared
        c.clear()
        wait_for(lambda: c.status()["drive_state"] == "DISABLED", 10.0 * SLOW, "drive cleared")
    enable(active)
