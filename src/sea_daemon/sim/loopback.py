"""An in-process python-can bus for fast lockstep runs: `LoopbackBus` is a real `can.BusABC`.

python-can's `virtual` bus deep-copies every frame per receiver (about 10 us a send here), which
alone would cap a 1 kHz lockstep run near 15x real time. This bus hands the sent `can.Message`
object itself to every other bus on the same channel (a deque per receiver, no lock on the
non-blocking path), so senders must build a fresh message per send and receivers must not mutate
what they get: both sides of this project do so. Blocking `recv(timeout)` works across threads.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import can

from sea_daemon.canframe import new_frame

__all__ = ["LoopbackBus", "new_frame"]

_channels: dict[str, list[LoopbackBus]] = {}
_channels_lock = threading.Lock()


class LoopbackBus(can.BusABC):
    """A CAN bus shared by every `LoopbackBus` opened on the same channel name in this process."""

    def __init__(self, channel: str = "loopback", receive_own_messages: bool = False, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"in-process loopback channel {channel!r}"
        self._channel_name = channel
        self._receive_own = receive_own_messages
        self._queue: deque[can.Message] = deque()
        self._cond = threading.Condition()
        self._waiting = False
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver `msg` (the object itself, timestamp kept) to every other bus on the channel."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        for peer in self._peers:
            if peer is self and not self._receive_own:
                continue
            peer._queue.append(msg)
            if peer._waiting:
                with peer._cond:
                    peer._cond.notify()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """A frame, or None after `timeout` [s]; the non-blocking path skips `BusABC.recv`.

        With no receive filters set, a queued frame (or, for `timeout` <= 0, its absence) is
        answered without python-can's generic filter loop and its per-frame debug log call: a
        lockstep tick makes eight of these calls, and this cuts each from about 1.5 us to 0.2 us.
        """
        if self._open and self._filters is None:
            q = self._queue
            if q:
                return q.popleft()
            if timeout is not None and timeout <= 0.0:
                return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        q = self._queue
        if q:
            return q.popleft(), False
        if timeout is not None and timeout <= 0.0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            self._waiting = True
            try:
                while not q and self._open:
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0.0:
                        break
                    self._cond.wait(remaining)
            finally:
                self._waiting = False
        return (q.popleft(), False) if q else (None, False)

    def pending(self) -> int:
        """Frames waiting in this bus's receive queue."""
        return len(self._queue)

    def shutdown(self) -> None:
        """Leave the channel; a blocked `recv` returns None."""
        if self._open:
            self._open = False
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self._channel_name, None)
            with self._cond:
                self._cond.notify_all()
        super().shutdown()
