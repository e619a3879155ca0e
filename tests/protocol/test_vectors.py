"""Golden frames (tests/data/protocol/test_vectors.yaml) against cantools and the codec."""

from __future__ import annotations

from typing import Any

import pytest
import yaml
from protocol_helpers import MESSAGE_NAMES, VECTORS_PATH, signal_values, typed

from sea_daemon.protocol.codec import Codec

VECTORS: list[dict[str, Any]] = yaml.safe_load(VECTORS_PATH.read_text(encoding="utf-8"))["vectors"]
IDS = [f"{v['message']}-{v['case']}" for v in VECTORS]


def test_every_message_has_several_vectors_with_extremes() -> None:
    """Each DBC message has at least four vectors, among them its min and max."""
    for name in MESSAGE_NAMES:
        cases = {v["case"] for v in VECTORS if v["message"] == name}
        assert len(cases) >= 4, name
        assert {"min", "max"} <= cases or {"zero", "max"} <= cases, name


def test_vectors_include_negative_values() -> None:
    """Signed signals are exercised with negative values."""
    negatives = {(v["message"], k) for v in VECTORS for k, x in v["values"].items() if x < 0}
    for name in ("DRIVE_CMD", "MOTOR_FB", "SPRING_FB", "TORQUE_FB", "DRIVE_STATUS"):
        assert any(m == name for m, _ in negatives), name


@pytest.mark.parametrize("vec", VECTORS, ids=IDS)
def test_cantools_agrees_with_vector(vec: dict[str, Any], db: Any) -> None:
    """cantools encodes the values to the bytes and decodes the bytes to the values."""
    msg = db.get_message_by_name(vec["message"])
    data = bytes.fromhex(vec["data"])
    assert msg.frame_id == vec["frame_id"]
    assert msg.length == vec["dlc"] == len(data)
    assert msg.encode(vec["values"], strict=True) == data
    assert msg.decode(data, decode_choices=False) == vec["values"]
    assert msg.decode(data, decode_choices=False, scaling=False) == vec["raw"]


@pytest.mark.parametrize("vec", VECTORS, ids=IDS)
def test_codec_agrees_with_vector(vec: dict[str, Any], codec: Codec) -> None:
    """The project's codec encodes to the same id and bytes and decodes to the same values."""
    name = vec["message"]
    data = bytes.fromhex(vec["data"])
    frame_id, encoded = codec.encode(typed(name, vec["values"]))
    assert (frame_id, encoded.hex()) == (vec["frame_id"], vec["data"])
    decoded = codec.decode(vec["frame_id"], data)
    assert type(decoded) is codec.codec_for(name).message_type
    assert signal_values(name, decoded) == vec["values"]
    assert codec.decoders()[vec["frame_id"]](bytearray(data)) == decoded
