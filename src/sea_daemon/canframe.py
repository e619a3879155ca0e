"""`new_frame`: a fresh standard data frame as a real `can.Message`, built in a third of the time.

Every simulated frame and every frame off a `sea_pipe` link is built here: `can.Message(...)`
spends about 1 us on its keyword handling and checks, paid per frame. Host and simulator both
use it, so it lives outside either room.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

__all__ = ["new_frame"]

#: `can.Message`'s attributes as python-can 4 defines them (its `__slots__`).
_MESSAGE_FIELDS = frozenset(
    {
        "timestamp",
        "arbitration_id",
        "is_extended_id",
        "is_remote_frame",
        "is_error_frame",
        "channel",
        "dlc",
        "data",
        "is_fd",
        "is_rx",
        "bitrate_switch",
        "error_state_indicator",
    }
)


def _fast_frame(
    frame_id: int,
    data: bytes,
    timestamp: float,
    _new: Callable[[type], Any] = object.__new__,
    _message: type = can.Message,
) -> can.Message:
    """A standard data frame built slot by slot: what `can.Message(...)` builds, in a third of
    its time (its keyword handling and checks cost about 1 us, paid for every simulated frame)."""
    m: can.Message = _new(_message)
    m.timestamp = timestamp
    m.arbitration_id = frame_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.data = d = bytearray(data)
    m.dlc = len(d)
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    return m


def _slow_frame(frame_id: int, data: bytes, timestamp: float) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=timestamp)


def _pick_frame_factory() -> Callable[[int, bytes, float], can.Message]:
    """The slot-by-slot builder if it reproduces `can.Message(...)` exactly, else the constructor."""
    slots = {s for cls in can.Message.__mro__ for s in getattr(cls, "__slots__", ())} - {"__weakref__"}
    if slots != _MESSAGE_FIELDS:
        return _slow_frame
    ref, fast = _slow_frame(0x123, b"\x01\x02", 1.5), _fast_frame(0x123, b"\x01\x02", 1.5)
    if any(getattr(ref, f) != getattr(fast, f) for f in _MESSAGE_FIELDS):  # pragma: no cover
        return _slow_frame
    return _fast_frame


#: `new_frame(frame_id, data, timestamp)`: a fresh standard data frame (a real `can.Message`).
new_frame = _pick_frame_factory()
