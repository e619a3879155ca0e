"""The bus layer: open any python-can interface by name, wrap its errors, drain without blocking.

python-can does the real work (SocketCAN, virtual, PCAN, ...). This module adds what the daemon
relies on: `ignore_config=True` so a stray ~/.canrc cannot change the bus, kernel-side receive
filters where the backend has them, a larger SocketCAN receive buffer, the project's error types,
controller state from error frames, and a non-blocking `drain` that keeps the backend's
timestamps. On SocketCAN the hot path (`drain`, `send`) reads and writes python-can's own socket
directly with MSG_DONTWAIT, skipping python-can's per-frame select, filter and logging layers
(measured under QEMU/TCG: about 1.5 ms per received frame through python-can); the frames are
the same `can.Message` objects with the kernel's receive timestamp.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
from collections.abc import Iterable, Iterator
from typing import Any

import can
from can.typechecking import CanFilter

from sea_daemon.errors import BusError
from sea_daemon.pipebus import PipeBus

log = logging.getLogger(__name__)

#: Frame id 11-bit mask for exact-id kernel filters.
STANDARD_ID_MASK = 0x7FF

# Error frame classes (linux/can/error.h): bits of the error frame's id; data[1] is the controller
# status when CAN_ERR_CRTL is set, data[6]/data[7] the tx/rx error counters with CAN_ERR_CNT.
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX_PASSIVE | TX_PASSIVE
CAN_ERR_CRTL_ACTIVE = 0x40

# struct can_frame / canfd_frame (linux/can.h): can_id, len, flags, 2 reserved, data.
_CAN_FRAME = struct.Struct("=IBBxx8s")
_CAN_HEAD = struct.Struct("=IB")
_CANFD_MTU = 72
_CAN_EFF_FLAG, _CAN_RTR_FLAG, _CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # what python-can enables on its socket
_TIMESPEC = struct.Struct("@ll")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size)


@contextlib.contextmanager
def error_check(what: str) -> Iterator[None]:
    """Turn python-can and OS errors raised inside the block into `BusError` naming `what`."""
    try:
        yield
    except BusError:
        raise
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"{what}: {exc}") from exc


def exact_filters(frame_ids: Iterable[int]) -> list[CanFilter]:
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
        self.bus_off = False
        self.error_passive = False
        self.error_counters = (0, 0)  # (tx, rx) from the last error frame that carried them
        self.last_error_frame = ""
        self.raw: can.BusABC
        self._sock: socket.socket | None = None  # SocketCAN fast path
        self._pipe: PipeBus | None = None  # sea_pipe fast path (no can.Message on send)
        if raw is not None:  # an already-open python-can bus (e.g. the lockstep loopback bus)
            self.raw = raw
            self._pipe = raw if isinstance(raw, PipeBus) else None
            return
        kwargs: dict[str, Any] = {"ignore_config": True, "receive_own_messages": False}
        if bitrate and interface not in ("virtual", "socketcan", "udp_multicast", "sea_pipe"):
            kwargs["bitrate"] = bitrate
        if receive_ids is not None and interface == "socketcan":
            kwargs["can_filters"] = exact_filters(receive_ids)
        with error_check(f"cannot open CAN bus {interface}:{channel}"):
            self.raw = can.Bus(interface=interface, channel=channel, **kwargs)
        if receive_buffer_bytes and interface == "socketcan":
            self._raise_receive_buffer(receive_buffer_bytes)
        sock = getattr(self.raw, "socket", None)
        if interface == "socketcan" and isinstance(sock, socket.socket):
            self._sock = sock
        if isinstance(self.raw, PipeBus):
            self._pipe = self.raw

    def _raise_receive_buffer(self, size: int) -> None:
        sock = getattr(self.raw, "socket", None)
        if isinstance(sock, socket.socket):
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
            except OSError as exc:  # pragma: no cover - depends on the kernel's rmem_max
                log.warning("could not raise SO_RCVBUF to %d: %s", size, exc)

    def set_receive_ids(self, frame_ids: Iterable[int]) -> bool:
        """SocketCAN: the kernel delivers only these standard ids (and error frames); True.

        Elsewhere a no-op (False): python-can's software filters make a non-blocking `recv`
        return None at the first filtered-out frame, which would cut `drain` short."""
        if self.interface != "socketcan":
            return False
        with error_check(f"set receive filters on {self.channel}"):
            self.raw.set_filters(exact_filters(frame_ids))
        return True

    def _on_error_frame(self, msg: can.Message) -> None:
        """Track the controller state from an error frame: bus-off, error passive, counters."""
        self.error_frames += 1
        cls = msg.arbitration_id
        data = bytes(msg.data)
        if cls & CAN_ERR_BUSOFF:
            if not self.bus_off:
                log.error("CAN %s: controller bus-off (error frame 0x%03X)", self.channel, cls)
            self.bus_off = True
        if cls & CAN_ERR_RESTARTED:
            if self.bus_off:
                log.warning("CAN %s: controller restarted after bus-off", self.channel)
            self.bus_off = False
            self.error_passive = False
        if cls & CAN_ERR_CRTL and len(data) > 1:
            if data[1] & CAN_ERR_CRTL_PASSIVE:
                self.error_passive = True
            if data[1] & CAN_ERR_CRTL_ACTIVE:
                self.error_passive = False
        if cls & CAN_ERR_CNT and len(data) > 7:
            self.error_counters = (data[6], data[7])
        self.last_error_frame = f"0x{cls:03X}#{data.hex().upper()}"

    def send(self, frame_id: int, data: bytes) -> None:
        """Send one standard data frame; a full queue or a bus that is down raises BusError."""
        sock = self._sock
        if sock is not None:
            try:
                sock.send(_CAN_FRAME.pack(frame_id, len(data), 0, bytes(data)), socket.MSG_DONTWAIT)
            except OSError as exc:
                raise BusError(f"send 0x{frame_id:03X} on {self.channel}: {exc}") from exc
            self.sent += 1
            return
        pipe = self._pipe
        if pipe is not None:
            try:
                pipe.send_frame(frame_id, data)  # a frame with no peer is dropped and counted
            except can.CanError as exc:
                raise BusError(f"send 0x{frame_id:03X} on {self.channel}: {exc}") from exc
            self.sent += 1
            return
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        try:  # not `error_check`: a context manager and its message cost 2 us per frame here
            self.raw.send(msg, timeout=0.0005)
        except (can.CanError, OSError, ValueError) as exc:
            raise BusError(f"send 0x{frame_id:03X} on {self.channel}: {exc}") from exc
        self.sent += 1

    def send_many(self, frames: list[tuple[int, bytes]]) -> None:
        """Send standard data frames in order; on `sea_pipe` as one datagram (one system call and
        one wake-up of the peer instead of one per frame). The first failure raises BusError."""
        pipe = self._pipe
        if pipe is None:
            for fid, data in frames:
                self.send(fid, data)
            return
        try:
            pipe.send_frames(frames)
        except can.CanError as exc:
            raise BusError(f"send on {self.channel}: {exc}") from exc
        self.sent += len(frames)

    def drain(self, max_frames: int = 256) -> list[can.Message]:
        """Every frame already received (at most `max_frames`), without blocking."""
        if self._sock is not None:
            return self._drain_socket(self._sock, max_frames)
        out: list[can.Message] = []
        try:
            if self._pipe is not None:
                out = self._pipe.drain_nowait(max_frames)
            else:
                recv = self.raw.recv
                for _ in range(max_frames):
                    msg = recv(0.0)
                    if msg is None:
                        break
                    out.append(msg)
        except (can.CanError, OSError, ValueError) as exc:
            self.received += len(out)
            raise BusError(f"receive on {self.channel}: {exc}") from exc
        for msg in out:
            if msg.is_error_frame:
                self._on_error_frame(msg)
        self.received += len(out)
        return out

    def _drain_socket(self, sock: socket.socket, max_frames: int) -> list[can.Message]:
        """`drain` on SocketCAN: recvmsg(MSG_DONTWAIT) on python-can's socket until it is empty."""
        out: list[can.Message] = []
        recvmsg = sock.recvmsg
        channel = self.channel
        for _ in range(max_frames):
            try:
                cf, anc, _flags, _addr = recvmsg(_CANFD_MTU, _ANC_SIZE, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.received += len(out)
                raise BusError(f"receive on {channel}: {exc}") from exc
            can_id, length = _CAN_HEAD.unpack_from(cf)
            stamp = 0.0
            for level, kind, cdata in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack_from(cdata)
                    stamp = sec + nsec * 1e-9
            extended = bool(can_id & _CAN_EFF_FLAG)
            msg = can.Message(
                timestamp=stamp,
                arbitration_id=can_id & (0x1FFFFFFF if extended else 0x7FF),
                is_extended_id=extended,
                is_remote_frame=bool(can_id & _CAN_RTR_FLAG),
                is_error_frame=bool(can_id & _CAN_ERR_FLAG),
                is_fd=len(cf) == _CANFD_MTU,
                dlc=length,
                data=cf[8 : 8 + length],
                channel=channel,
                check=False,
            )
            if msg.is_error_frame:
                self._on_error_frame(msg)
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
                self._on_error_frame(msg)
        return msg

    @property
    def state(self) -> str:
        """ACTIVE, PASSIVE or ERROR (bus-off): from error frames seen, else python-can's view."""
        if self.bus_off:
            return "ERROR"
        if self.error_passive:
            return "PASSIVE"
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
