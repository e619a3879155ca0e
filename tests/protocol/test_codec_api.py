"""Edges of the codec's API and its load-time checks of the DBC."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from protocol_helpers import DBC_PATH

from sea_daemon.errors import FrameLengthError, ProtocolError, SignalRangeError
from sea_daemon.protocol.codec import Codec, default_dbc_path, load_codec
from sea_daemon.protocol.messages import DriveCmd, Heartbeat, MotorFb, Sync, TorqueFb


def test_package_dbc_is_the_firmware_protocol_dbc() -> None:
    """The DBC the package loads by default is firmware_protocol/sea.dbc."""
    assert default_dbc_path().read_bytes() == DBC_PATH.read_bytes()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "0.1", None])
def test_non_numbers_are_range_errors(bad: Any, codec: Codec) -> None:
    """NaN, infinities and non-numbers never reach the wire."""
    with pytest.raises(SignalRangeError):
        codec.encode(DriveCmd(bad, 0.0, 0, 1, 0, 1, 20))


def test_integer_signals_take_ints_bools_and_integral_floats(codec: Codec) -> None:
    """True and 3.0 encode like 1 and 3; 3.5 is refused."""
    ref = codec.encode(DriveCmd(0.0, 0.0, 0, 1, 0, 3, 20))
    assert codec.encode(DriveCmd(0.0, 0.0, 0, True, 0, 3.0, 20)) == ref  # type: ignore[arg-type]
    with pytest.raises(SignalRangeError, match="Seq"):
        codec.encode(DriveCmd(0.0, 0.0, 0, 1, 0, 3.5, 20))  # type: ignore[arg-type]


def test_range_error_names_signal_range_and_unit(codec: Codec) -> None:
    """The message says which signal, what value and the allowed range with its unit."""
    with pytest.raises(SignalRangeError, match=r"TorqueCmd: 0\.5 outside \[-0\.32768, 0\.32767\] Nm"):
        codec.encode(DriveCmd(0.5, 0.0, 0, 1, 0, 1, 20))
    with pytest.raises(SignalRangeError, match=r"WatchdogMs: 0 outside \[1, 255\] ms"):
        codec.encode(DriveCmd(0.0, 0.0, 0, 1, 0, 1, 0))


def test_value_just_beyond_range_is_refused_though_it_rounds_inside(codec: Codec) -> None:
    """-0.327684 Nm rounds to raw -32768 but is below the DBC minimum: refused, like cantools."""
    with pytest.raises(SignalRangeError):
        codec.encode(DriveCmd(-0.327684, 0.0, 0, 1, 0, 1, 20))


def test_maximum_velocity_decodes_though_its_float_exceeds_max(codec: Codec) -> None:
    """Raw 32767 * 0.05 = 1638.3500000000001 > 1638.35, yet it is what 1638.35 encodes to."""
    fid, data = codec.encode(MotorFb(0, 1638.35, 0))
    assert codec.decode(fid, data).velocity == pytest.approx(1638.35)


def test_decoders_are_a_copy_and_decode_bytearray_and_memoryview(codec: Codec) -> None:
    """The hot-path dict is the caller's to filter; buffers other than bytes work."""
    table = codec.decoders()
    table.clear()
    fid, data = codec.encode(TorqueFb(-1.5, 0, 9))
    assert codec.decoders()[fid](memoryview(data)) == TorqueFb(-1.5, 0, 9)
    with pytest.raises(FrameLengthError, match="TORQUE_FB: expected 4 bytes, got 3"):
        codec.decoders()[fid](bytearray(data[:3]))


def test_per_node_message_with_unknown_node_is_refused(codec: Codec) -> None:
    """Heartbeat(node 9) names no DBC message."""
    with pytest.raises(ProtocolError, match="no DBC message"):
        codec.encode(Heartbeat(9, 1, 0))


def test_sync_counter_wraps_at_16_bits(codec: Codec) -> None:
    """65535 is the last counter value; 65536 is out of range (the host wraps it)."""
    assert codec.encode(Sync(65535))[1] == b"\xff\xff"
    with pytest.raises(SignalRangeError):
        codec.encode(Sync(65536))


# -- load-time checks of the DBC ------------------------------------------------------------

MINI = """VERSION ""
NS_ :
BS_:
BU_: HOST DRIVE
BO_ 258 CMD: 2 HOST
 SG_ {signal}
BA_DEF_ BU_ "NodeId" INT 0 15;
BA_DEF_ "ProtocolVersionMajor" INT 0 255;
BA_DEF_ "ProtocolVersionMinor" INT 0 255;
BA_ "ProtocolVersionMajor" 1;
BA_ "ProtocolVersionMinor" 0;
BA_ "NodeId" BU_ HOST 1;
BA_ "NodeId" BU_ DRIVE 2;
"""


def load_mini(tmp_path: Path, signal: str, monkeypatch: pytest.MonkeyPatch) -> Codec:
    """Load a one-message DBC whose message stands in for DRIVE_CMD's typed message."""
    from sea_daemon.protocol import codec as codec_module

    path = tmp_path / "mini.dbc"
    path.write_text(MINI.format(signal=signal), encoding="utf-8")
    monkeypatch.setitem(codec_module.MESSAGE_TYPES, "CMD", Sync)
    return load_codec(path)


def test_mini_dbc_loads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The fixture DBC itself is fine (so the refusals below are about the signal)."""
    dut = load_mini(tmp_path, 'Counter : 0|16@1+ (1,0) [0|65535] "" DRIVE', monkeypatch)
    assert dut.decode(0x102, b"\x01\x02") == Sync(0x0201)


def test_big_endian_signal_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The protocol is little endian only."""
    with pytest.raises(ProtocolError, match="little-endian"):
        load_mini(tmp_path, 'Counter : 7|16@0+ (1,0) [0|65535] "" DRIVE', monkeypatch)


def test_range_off_the_scale_grid_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """max 1.0 with scale 0.6: 1.0 would encode to raw 2 = 1.2, which would not decode."""
    with pytest.raises(ProtocolError, match="not on the scale grid"):
        load_mini(tmp_path, 'Counter : 0|16@1+ (0.6,0) [0|1] "" DRIVE', monkeypatch)
