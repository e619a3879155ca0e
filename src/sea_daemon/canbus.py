"""The bus layer: open any python-can interface by name, wrap its errors, drain without blocking.

python-can does the real work (SocketCAN, virtual, PCAN, ...). This module adds what the daemon
relies on: `ignore_config=True` so a stray ~/.canrc cannot change the bus, kernel-side receive
filters where the backend has them, a larger SocketCAN receive buffer, the project's error types,
and a non-blocking `drain` that keeps the backend's timestamps.
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections.abc import Iterable, Iterator
from typing import Any

import can

from sea_daemon.errors import BusError

log = logging.getLogger(__name__)

#: Frame id 11-bit mask for exact-id kernel filters.
STANDARD_ID_MASK = 0x7FF


@contextlib.contextmanager
def error_check(what: str) -> Iterator[None]:
    """Turn python-can and OS errors raised inside the block into `BusError` naming `what`."""
    try:
        yield
    except BusError:
        raise
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"{what}: {exc}") from exc


def exact_filters(frame_ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can filter list that passes exactly these standard ids (kernel-side on SocketCAN)."""
    return [{"can_id": fid, "can_mask": STANDARD_ID_MASK, "extended": False} for fid in sorted(frame_ids)]


class CanBus:
    """A python-can bus with the daemon's conventions; `raw` is the python-can object."""

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int | None = None,
        receive_ids: Iterable[int] | None = None,
        receive_buffer_bytes: int = 0,
        raw: can.BusABC | None = None,
    ) -> None:
        self.interface = interface
        self.channel = channel
        self.sent = 0
        self.received = 0
        self.error_frames = 0
        self.raw: can.BusABC
        if raw is not None:  # an already-open python-can bus (e.g. the lockstep loopback bus)
            self.raw = raw
            return
        kwargs: dict[str, Any] = {"ignore_config": True, "receive_own_messages": False}
        if bitrate and interface not in ("virtual", "socketcan", "udp_multicast"):
            kwargs["bitrate"] = bitrate
        if receive_ids is not None:
            kwargs["can_filters"] = exact_filters(receive_ids)
        with error_check(f"cannot open CAN bus {interface}:{channel}"):
            self.raw = can.Bus(interface=interface, channel=channel, **kwargs)
        if receive_buffer_bytes and interface == "socketcan":
            self._raise_receive_buffer(receive_buffer_bytes)

    def _raise_receive_buffer(self, size: int) -> None:
        sock = getattr(self.raw, "socket", None)
        if isinstance(sock, socket.socket):
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
            except OSError as exc:  # pragma: no cover - depends on the kernel's rmem_max
                log.warning("could not raise SO_RCVBUF to %d: %s", size, exc)

    def send(self, frame_id: int, data: bytes) -> None:
        """Send one standard data frame; a full queue or a bus that is down raises BusError."""
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        with error_check(f"send 0x{frame_id:03X} on {self.channel}"):
            self.raw.send(msg, timeout=0.0005)
        self.sent += 1

    def drain(self, max_frames: int = 256) -> list[can.Message]:
        """Every frame already received (at most `max_frames`), without blocking."""
        out: list[can.Message] = []
        recv = self.raw.recv
        with error_check(f"receive on {self.channel}"):
            for _ in range(max_frames):
                msg = recv(0.0)
                if msg is None:
                    break
                if msg.is_error_frame:
                    self.error_frames += 1
                out.append(msg)
        self.received += len(out)
        return out

    def recv(self, timeout: float) -> can.Message | None:
        """One frame or None after `timeout` seconds."""
        with error_check(f"receive on {self.channel}"):
            msg = self.raw.recv(timeout)
        if msg is not None:
            self.received += 1
            if msg.is_error_frame:
                self.error_frames += 1
        return msg

    @property
    def state(self) -> str:
        """python-can's view of the bus state: ACTIVE, PASSIVE or ERROR (bus-off)."""
        try:
            return str(self.raw.state.name)
        except (NotImplementedError, AttributeError):
            return "ACTIVE"

    def close(self) -> None:
        """Shut the bus down; safe to call twice."""
        with contextlib.suppress(Exception):
            self.raw.shutdown()

    def __enter__(self) -> CanBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
