"""Bus-load arithmetic, and that PROTOCOL.md states the numbers the function computes."""

from __future__ import annotations

import re

import pytest
from protocol_helpers import ROOT

from sea_daemon.protocol.busload import bus_load, frame_bits, frame_bits_unstuffed
from sea_daemon.protocol.codec import Codec

PROTOCOL_MD = ROOT / "firmware_protocol" / "PROTOCOL.md"


@pytest.mark.parametrize(("dlc", "bits"), [(0, 55), (1, 65), (2, 75), (4, 95), (5, 105), (7, 125), (8, 135)])
def test_worst_case_frame_bits(dlc: int, bits: int) -> None:
    """8n + 47 + floor((34 + 8n - 1) / 4): 135 bits for 8 bytes, the textbook worst case."""
    assert frame_bits(dlc) == bits
    assert frame_bits_unstuffed(dlc) == 8 * dlc + 47


@pytest.mark.parametrize("dlc", [-1, 9])
def test_frame_bits_refuses_impossible_lengths(dlc: int) -> None:
    """Classic CAN carries 0..8 bytes."""
    with pytest.raises(ValueError, match=r"0\.\.8"):
        frame_bits(dlc)


def test_per_cycle_membership_comes_from_the_dbc(codec: Codec) -> None:
    """SYNC, DRIVE_CMD and the three OnSync feedback frames go out every cycle; nothing else."""
    load = bus_load(codec.layouts, 1000.0)
    per_cycle = {line.name for line in load.lines if line.per_cycle}
    assert per_cycle == {"SYNC", "DRIVE_CMD", "MOTOR_FB", "SPRING_FB", "TORQUE_FB"}
    rates = {line.name: line.rate_hz for line in load.lines}
    assert rates["DRIVE_STATUS"] == 100.0
    assert rates["HEARTBEAT_DRIVE"] == 10.0
    assert rates["ESTOP"] == rates["VERSION_REQ"] == rates["VERSION_DRIVE"] == 0.0


def test_load_at_1khz_and_2khz(codec: Codec) -> None:
    """Hand sum: 525 bits per cycle + 135 at 100 Hz + 4 x 105 at 10 Hz."""
    one = bus_load(codec.layouts, 1000.0, 1_000_000)
    assert one.cycle_bits == 135 + 75 + 125 + 95 + 95
    assert one.bits_per_s == 525 * 1000 + 135 * 100 + 4 * 105 * 10
    assert one.load == pytest.approx(0.5427)
    assert one.fits
    two = bus_load(codec.layouts, 2000.0, 1_000_000)
    assert two.bits_per_s == 525 * 2000 + 135 * 100 + 4 * 105 * 10
    assert two.load > 1.0
    assert not two.fits
    lean = bus_load(codec.layouts, 2000.0, 1_000_000, without=("TORQUE_FB", "HEARTBEAT_TSENSOR"))
    assert lean.load < 1.0
    assert not lean.fits  # 430 + 135 bits exceed the 500 us period


def test_unknown_message_in_without_is_refused(codec: Codec) -> None:
    """A typo in `without` is an error, not a silently smaller load."""
    with pytest.raises(ValueError, match="TORQUE_FBX"):
        bus_load(codec.layouts, 1000.0, without=("TORQUE_FBX",))


def test_protocol_md_states_the_computed_bus_load(codec: Codec) -> None:
    """Every "Bus load" cell of PROTOCOL.md's table equals the function's output."""
    text = PROTOCOL_MD.read_text(encoding="utf-8")
    rows = re.findall(r"^\| (\d+) Hz \| (all|no torque sensor) \|.*\*\*([\d.]+) %\*\*", text, re.M)
    assert len(rows) == 4
    for rate, boards, percent in rows:
        without = () if boards == "all" else ("TORQUE_FB", "HEARTBEAT_TSENSOR")
        load = bus_load(codec.layouts, float(rate), 1_000_000, without)
        assert percent == f"{100 * load.load:.2f}"
    totals = re.findall(r"^\| \*\*Total\*\* \|.*\| \*\*([\d,]+)\*\* \| \*\*([\d,]+)\*\* \|$", text, re.M)
    assert totals == [
        (
            f"{bus_load(codec.layouts, 1000.0).bits_per_s:,.0f}",
            f"{bus_load(codec.layouts, 2000.0).bits_per_s:,.0f}",
        )
    ]
