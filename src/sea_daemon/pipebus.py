"""`sea_pipe`: a point-to-point CAN link between two processes of this machine, as a python-can bus.

`sea daemon --sim` runs the simulated SEA in a child process on the other end of one of these
links, so the simulator never shares the daemon's GIL (in a thread it did, issue 5). The link is
a pair of AF_UNIX datagram sockets in the abstract namespace, ``\\0sea-can-pipe/<channel>/0`` and
``/1``: the first process to open a channel takes end 0, the second end 1, a third is refused.
A frame is a 24-byte record (the sender's timestamp, the SocketCAN can_id with its flags, dlc,
data): no serialization library on the hot path. A datagram carries one record or several:
`send_frames` and `batch()` put what a node emits at one instant (the daemon's DRIVE_CMD + SYNC,
the boards' answers to a SYNC) in one datagram, seen by the receiver as separate frames. Each
datagram costs a system call on both sides and a wake-up of the peer's CPU.

Each end connects to the other when it opens, on its first send or receipt, and again after the
peer went away and came back. Two sockets connected to each other are exempt from the kernel's
10-datagram receive queue (`net.unix.max_dgram_qlen`), so a receiver that stalls finds what was
sent meanwhile (up to the sender's send buffer, about 250 datagrams) rather than losing all but
10. A frame sent while no peer is there, or into a full buffer, is dropped and counted in
`dropped`, as frames no node acknowledges are lost on CAN; `send` never blocks. The names vanish
with the process, so a peer killed with SIGKILL can be restarted on the same channel.

Registered as the python-can interface ``sea_pipe`` (entry point in pyproject.toml):
``can.Bus(interface="sea_pipe", channel="lab")``, ``sea sim --interface sea_pipe --channel lab``.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
import struct
import time
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

import can

from sea_daemon.canframe import new_frame

__all__ = ["FRAME", "PipeBus", "peer_present"]

#: One frame: sender's timestamp [s], can_id (SocketCAN flags in the top bits), dlc, data.
FRAME = struct.Struct("=dIB3x8s")
#: Frames per datagram at most (a batch beyond it is split).
MAX_BATCH = 64
_EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000
_GONE = (errno.ECONNREFUSED, errno.ENOENT, errno.ENOTCONN, errno.EDESTADDRREQ, errno.ECONNRESET)


def _address(channel: str, end: int) -> bytes:
    return b"\0sea-can-pipe/" + channel.encode() + b"/" + str(end).encode()


def peer_present(channel: str, end: int) -> bool:
    """True if end `end` of `channel` is open in some process: a datagram connect succeeds, or
    is refused with EPERM because that end is already connected to its peer."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(_address(channel, end))
        except OSError as exc:
            return exc.errno == errno.EPERM
    return True


class PipeBus(can.BusABC):
    """One end of a `sea_pipe` channel (see the module docstring)."""

    def __init__(self, channel: str = "sea", receive_own_messages: bool = False, **kwargs: Any) -> None:
        if not channel or "/" in channel or "\0" in channel:
            raise can.CanInitializationError(f"sea_pipe channel must be a plain name, not {channel!r}")
        super().__init__(channel=channel, **kwargs)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.end = -1
        for end in (0, 1):
            try:
                self._sock.bind(_address(channel, end))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    continue
                self._sock.close()
                raise can.CanInitializationError(f"sea_pipe {channel!r}: {exc}") from exc
            self.end = end
            break
        if self.end < 0:
            self._sock.close()
            raise can.CanInitializationError(
                f"sea_pipe channel {channel!r} already has both ends open (two other processes)"
            )
        self._sock.setblocking(False)
        # readiness without an exception: an empty recv raises BlockingIOError, which costs the
        # daemon's cycle (whose drain usually finds nothing after the read-ahead) 3-5 us cold
        self._readable = select.poll()
        self._readable.register(self._sock.fileno(), select.POLLIN)
        self._peer = _address(channel, 1 - self.end)
        self._connected = False
        self._open = True
        self._rx: deque[can.Message] = deque()  # frames of a datagram not yet handed out
        self._tx: list[bytes] | None = None  # records held by `batch()`
        self.channel_info = f"sea_pipe {channel!r} end {self.end} (AF_UNIX datagrams)"
        self.dropped = 0
        self.sent = 0
        self._connect()  # the second end to open connects at once; the first on traffic

    def fileno(self) -> int:
        """The socket, for select-based waiting (python-can's Notifier)."""
        return self._sock.fileno()

    def _connect(self) -> bool:
        """Connect to the peer's end if it is open (a failed try costs one syscall, ~2 us)."""
        try:
            self._sock.connect(self._peer)
        except OSError:
            return False
        self._connected = True
        return True

    def send_frame(
        self, frame_id: int, data: bytes, timestamp: float = 0.0, flags: int = 0, dlc: int = -1
    ) -> bool:
        """Send one frame without building a `can.Message`; False if it was dropped (no peer, or
        the peer's buffer is full). Inside `batch()` the frame waits for the batch's end."""
        length = len(data) if dlc < 0 else dlc  # a remote frame has a dlc and no data
        record = FRAME.pack(timestamp or time.time(), frame_id | flags, length, bytes(data))
        if self._tx is not None:
            self._tx.append(record)
            return True
        return self._send_packet(record, 1)

    def send_frames(self, frames: Iterable[tuple[int, bytes]]) -> bool:
        """Send standard data frames (id, data) stamped now, as one datagram; False if dropped."""
        stamp = time.time()
        pack = FRAME.pack
        records = [pack(stamp, fid, len(data), bytes(data)) for fid, data in frames]
        if self._tx is not None:
            self._tx.extend(records)
            return True
        return self._send_records(records)

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Hold every frame sent inside the block and send them as one datagram at its end."""
        if self._tx is not None:  # nested: the outer batch sends
            yield
            return
        self._tx = []
        try:
            yield
        finally:
            records, self._tx = self._tx, None
            if records:
                self._send_records(records)

    def _send_records(self, records: list[bytes]) -> bool:
        ok = True
        for i in range(0, len(records), MAX_BATCH):
            chunk = records[i : i + MAX_BATCH]
            ok = self._send_packet(b"".join(chunk), len(chunk)) and ok
        return ok

    def _send_packet(self, packet: bytes, frames: int) -> bool:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        if not self._connected and not self._connect():
            self.dropped += frames
            return False
        try:
            self._sock.send(packet)
        except BlockingIOError:
            self.dropped += frames
            return False
        except OSError as exc:
            if exc.errno not in _GONE:
                raise can.CanOperationError(f"sea_pipe send: {exc}") from exc
            self._connected = False  # the peer went away; reconnect on a later send
            self.dropped += frames
            return False
        self.sent += frames
        return True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` (its timestamp travels with it); never blocks, drops when no peer listens."""
        flags = (_EFF if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
        flags |= _ERR if msg.is_error_frame else 0
        if len(msg.data) > 8:
            raise can.CanOperationError("sea_pipe carries classic CAN frames (8 data bytes at most)")
        data = b"" if msg.is_remote_frame else bytes(msg.data)
        self.send_frame(msg.arbitration_id, data, msg.timestamp, flags, msg.dlc)

    @staticmethod
    def _message(stamp: float, can_id: int, dlc: int, data: bytes) -> can.Message:
        if not can_id & 0xE0000000:  # the common case: a standard data frame
            return new_frame(can_id, data[:dlc], stamp)
        extended = bool(can_id & _EFF)
        return can.Message(
            timestamp=stamp,
            arbitration_id=can_id & (0x1FFFFFFF if extended else 0x7FF),
            is_extended_id=extended,
            is_remote_frame=bool(can_id & _RTR),
            is_error_frame=bool(can_id & _ERR),
            dlc=dlc,
            data=None if can_id & _RTR else data[:dlc],
            check=False,
        )

    def _fill(self, wanted: int) -> None:
        """Read datagrams without blocking into the backlog until it holds `wanted` frames or
        none is left; then connect back to the sender if not yet connected."""
        rx = self._rx
        recv = self._sock.recv
        size = FRAME.size
        message = self._message
        got = False
        while len(rx) < wanted:
            try:
                packet = recv(size * MAX_BATCH)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in _GONE:  # a peer that vanished: nothing more to read
                    break
                raise can.CanOperationError(f"sea_pipe receive: {exc}") from exc
            got = True
            if len(packet) % size == 0:  # anything else is not from a sea_pipe end: dropped
                rx.extend(message(*fields) for fields in FRAME.iter_unpack(packet))
        if got and not self._connected:
            # connect back to the sender: only then is this end exempt from the kernel's
            # 10-datagram queue limit for the frames that follow
            self._connect()

    def drain_nowait(self, max_frames: int = 256) -> list[can.Message]:
        """Every frame already received (at most `max_frames`), without blocking."""
        if not self._rx and self._connected:
            # the daemon's every cycle: straight into the result, no backlog
            out: list[can.Message] = []
            recv = self._sock.recv
            size = FRAME.size
            message = self._message
            readable = self._readable.poll
            while len(out) < max_frames and readable(0):
                try:
                    packet = recv(size * MAX_BATCH)
                except (BlockingIOError, InterruptedError):
                    return out
                except OSError as exc:
                    if exc.errno in _GONE:
                        return out
                    raise can.CanOperationError(f"sea_pipe receive: {exc}") from exc
                if len(packet) % size == 0:
                    out += [message(*fields) for fields in FRAME.iter_unpack(packet)]
            if len(out) > max_frames:
                self._rx.extend(out[max_frames:])
                del out[max_frames:]
            return out
        self._fill(max_frames)
        rx = self._rx
        if len(rx) <= max_frames:
            out = list(rx)
            rx.clear()
            return out
        return [rx.popleft() for _ in range(max_frames)]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        deadline = None if timeout is None else time.monotonic() + timeout
        rx = self._rx
        while True:
            if not rx:
                self._fill(1)
            if rx:
                return rx.popleft(), False
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0.0:
                return None, False
            try:
                ready, _, _ = select.select([self._sock], [], [], remaining)
            except InterruptedError:  # pragma: no cover - PEP 475 retries select itself
                continue
            if not ready and deadline is not None:
                return None, False

    def shutdown(self) -> None:
        """Close this end (its name is free again at once)."""
        if self._open:
            self._open = False
            self._sock.close()
        super().shutdown()
