"""`sea monitor`: the live dashboard's event loop (screen, keys, connection, reconnection).

One thread, one socket to the daemon. Each frame (10 Hz by default) drains the telemetry the
daemon pushed since the last frame (a 50 Hz subscription of a few fields), asks for one status
snapshot and redraws; between frames it waits in `select` on the keyboard, so a key is handled
at once. The terminal is put in cbreak mode (keys without Enter, Ctrl-C still a signal) and
restored on every exit path: quit, Ctrl-C, SIGTERM/SIGHUP, or an error. When the daemon is not
there the screen says so and a connection is retried every second.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import termios
import time
import tty
from collections.abc import Iterator
from typing import Any

from rich.console import Console

from sea_daemon.client import Client, DaemonNotRunning
from sea_daemon.errors import ApiError
from sea_daemon.monitor.state import TELEMETRY_FIELDS, MonitorState
from sea_daemon.monitor.terminal import FullScreen
from sea_daemon.monitor.view import KEYMAP, render

RETRY_S = 1.0
#: Timeout of one request [s]: a daemon this slow to answer counts as gone.
REQUEST_TIMEOUT_S = 2.0


@contextlib.contextmanager
def cbreak(fd: int | None) -> Iterator[int | None]:
    """Keys one at a time without echo (signals still work); the old mode back on exit."""
    if fd is None or not os.isatty(fd):
        yield None
        return
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd, termios.TCSANOW)
        yield fd
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


@contextlib.contextmanager
def exit_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise KeyboardInterrupt, so the same clean-up runs as for Ctrl-C."""

    def handler(signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def drain_telemetry(client: Client, timeout: float = 0.0) -> list[dict[str, Any]]:
    """Telemetry batches pushed since the last call, waiting at most `timeout` s: the dashboard
    polls from its own event loop instead of blocking in `Client.telemetry`."""
    return client.poll_telemetry(timeout)


class Link:
    """The dashboard's connection: connect and subscribe, poll, send commands; errors -> down."""

    def __init__(self, state: MonitorState, telemetry_hz: float) -> None:
        self.state = state
        self.telemetry_hz = telemetry_hz
        self.client: Client | None = None

    def connect(self, wall: float) -> bool:
        """Try once to connect and subscribe; on failure the state says why."""
        try:
            client = Client(self.state.socket_path, timeout=REQUEST_TIMEOUT_S)
        except (DaemonNotRunning, OSError) as exc:
            self.state.on_disconnected(str(exc), wall)
            return False
        try:
            sub = client.call("subscribe", rate_hz=self.telemetry_hz, fields=list(TELEMETRY_FIELDS))
        except (ApiError, DaemonNotRunning, OSError) as exc:
            client.close()
            self.state.on_disconnected(f"subscribe failed: {exc}", wall)
            return False
        self.client = client
        self.state.telemetry_hz = float(sub.get("rate_hz", self.telemetry_hz))
        self.state.on_connected()
        return True

    def _lost(self, exc: BaseException, wall: float) -> None:
        if self.client is not None:
            self.client.close()
        self.client = None
        self.state.on_disconnected(f"connection lost: {exc}", wall)

    def poll(self, wall: float) -> None:
        """Take the telemetry pushed since the last frame, then one status snapshot."""
        if self.client is None:
            return
        try:
            for batch in drain_telemetry(self.client):
                self.state.on_telemetry(batch)
            self.state.on_status(self.client.status())
        except ApiError as exc:
            if exc.code == "timeout":
                self._lost(exc, wall)
            else:
                self.state.say(f"status: {exc}", "red", wall)
        except (DaemonNotRunning, OSError, ValueError) as exc:
            self._lost(exc, wall)

    def command(self, op: str, wall: float) -> None:
        """Send an operator command and show its answer in the footer."""
        if self.client is None:
            what = "nothing to stop: no daemon is running" if op == "estop" else "no daemon"
            self.state.say(f"{op}: {what}", "yellow", wall)
            return
        try:
            result = self.client.call(op)
        except ApiError as exc:
            if exc.code == "timeout":
                self._lost(exc, wall)
            self.state.say(f"{op} refused: {str(exc).split(': ', 1)[-1]}", "bold red", wall)
            return
        except (DaemonNotRunning, OSError, ValueError) as exc:
            self._lost(exc, wall)
            self.state.say(f"{op} failed: connection lost", "bold red", wall)
            return
        style = "bold red" if op == "estop" else "green"
        self.state.say(f"{op}: {result}", style, wall)

    def close(self) -> None:
        """Close the connection (the daemon drops the subscription)."""
        if self.client is not None:
            self.client.close()
            self.client = None


def run_monitor(
    socket_path: str,
    rate_hz: float = 10.0,
    telemetry_hz: float = 50.0,
    window_s: float = 10.0,
    console: Console | None = None,
    stdin_fd: int | None = None,
) -> int:
    """Run the dashboard until 'q' (0) or Ctrl-C / SIGTERM (130)."""
    console = console or Console()
    fd = sys.stdin.fileno() if stdin_fd is None else stdin_fd
    state = MonitorState(socket_path, window_s=window_s, telemetry_hz=telemetry_hz)
    link = Link(state, telemetry_hz)
    period = 1.0 / rate_hz
    code = 0
    try:
        with (
            exit_on_signals(),
            cbreak(fd) as keys,
            FullScreen(console) as screen,
        ):

            def draw() -> None:
                width, height = console.size
                screen.draw(render(state, width, height, time.time()), width, height)

            next_frame = time.monotonic()
            next_retry = next_frame
            while True:
                timeout = max(0.0, next_frame - time.monotonic())
                if keys is not None:
                    ready = select.select([keys], [], [], timeout)[0]
                    if ready:
                        data = os.read(keys, 64)
                        if not data:  # the terminal went away
                            break
                        ops = [KEYMAP[ch] for ch in data.decode(errors="ignore") if ch in KEYMAP]
                        if "quit" in ops:
                            break
                        # each op once per read, an e-stop before anything else
                        for op in sorted(dict.fromkeys(ops), key=lambda o: o != "estop"):
                            link.command(op, time.time())
                        if ops:
                            link.poll(time.time())
                            draw()
                        continue
                else:
                    time.sleep(timeout)
                now = time.monotonic()
                if now < next_frame:
                    continue
                next_frame = max(next_frame + period, now)
                if link.client is None and now >= next_retry:
                    next_retry = now + RETRY_S
                    link.connect(time.time())
                link.poll(time.time())
                draw()
    except KeyboardInterrupt:
        code = 130
    finally:
        link.close()
    return code
