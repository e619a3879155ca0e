"""Helpers shared by the protocol tests: the reference database, typed-message conversions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools

from sea_daemon.protocol.messages import MESSAGE_TYPES, Message

ROOT = Path(__file__).resolve().parents[2]
DBC_PATH = ROOT / "firmware_protocol" / "sea.dbc"
VECTORS_PATH = ROOT / "tests" / "data" / "protocol" / "test_vectors.yaml"
#: cantools' strict-encode tolerance around [min|max], in scale steps.
CANTOOLS_TOL = 1e-6

REFERENCE_DB: Any = cantools.database.load_file(str(DBC_PATH), strict=True)
MESSAGE_NAMES = [m.name for m in REFERENCE_DB.messages]


def per_node(name: str) -> bool:
    """True when the typed message of `name` has a leading `node` field."""
    return MESSAGE_TYPES[name]._fields[0] == "node"


def typed(name: str, values: dict[str, Any]) -> Message:
    """Typed message of DBC message `name` from physical values by DBC signal name."""
    msg = REFERENCE_DB.get_message_by_name(name)
    args = [values[s.name] for s in msg.signals]
    if per_node(name):
        args.insert(0, msg.frame_id & 0xF)
    return MESSAGE_TYPES[name](*args)


def signal_values(name: str, msg: Message) -> dict[str, Any]:
    """Physical values by DBC signal name of a typed message (drops the `node` field)."""
    fields = list(msg)[1:] if per_node(name) else list(msg)
    sigs = REFERENCE_DB.get_message_by_name(name).signals
    return {s.name: v for s, v in zip(sigs, fields, strict=True)}


def in_range(sig: Any, value: float) -> bool:
    """cantools' strict-encode range test of one physical value."""
    tol = abs(sig.conversion.scale) * CANTOOLS_TOL
    return bool(sig.minimum - tol <= value <= sig.maximum + tol)
