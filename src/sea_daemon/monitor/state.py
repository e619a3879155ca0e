"""What the dashboard knows: the last status, a window of telemetry, rates derived from counters.

Pure bookkeeping with no I/O, so the view can be tested from hand-made snapshots: `on_status`
takes a status snapshot (the API's `status` result), `on_telemetry` a subscription batch, and
frame rates per node and the bus load are differences of the daemon's counters over about a
second of daemon time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from sea_daemon.protocol.busload import frame_bits

#: Telemetry fields the dashboard subscribes to (a subset keeps the daemon's JSON work small).
TELEMETRY_FIELDS: tuple[str, ...] = (
    "t",
    "tau_ref",
    "tau_cmd",
    "tau_hat",
    "tau_dfm",
    "tau_mdob",
    "tau_tfob",
    "tau_kalman",
    "tau_sensor",
    "theta_s",
    "omega_m",
    "lateness_us",
    "work_us",
    "age_drive_us",
    "age_spring_us",
    "age_tsensor_us",
    "trip",
    "profile_cycle",
)
#: Series kept for plots and window maxima.
HISTORY_FIELDS: tuple[str, ...] = (
    "t",
    "tau_ref",
    "tau_sensor",
    "tau_hat",
    "lateness_us",
    "age_drive_us",
    "age_spring_us",
    "age_tsensor_us",
)
#: Counters differenced into rates: name -> path in the status snapshot.
RATE_COUNTERS: dict[str, tuple[str, ...]] = {
    "host_tx": ("bus", "sent"),
    "rx_total": ("frames", "total"),
    "error_frames": ("frames", "error_frames"),
}
NODES = ("drive", "spring", "tsensor")
#: Rates are differences over at least this much daemon time [s].
RATE_WINDOW_S = 1.0
#: Bits of an 8-byte classic CAN frame with worst-case stuffing: the bus-load estimate's frame.
WORST_FRAME_BITS = frame_bits(8)


def _dig(d: dict[str, Any], path: tuple[str, ...]) -> float | None:
    cur: Any = d
    for key in path:
        if not isinstance(cur, dict) or key not in cur:
            return None
        cur = cur[key]
    return float(cur) if isinstance(cur, int | float) and not isinstance(cur, bool) else None


def num(value: Any) -> float:
    """A telemetry value as a float (JSON null, the wire's nan, becomes nan)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return math.nan


@dataclass
class MonitorState:
    """Connection state, the latest snapshot and a window of telemetry, updated by the app."""

    socket_path: str
    window_s: float = 10.0
    telemetry_hz: float = 50.0
    connected: bool = False
    down_reason: str = "not connected yet"  # why the outage began
    last_attempt: str = ""  # what the latest connection attempt said
    down_since: float = 0.0  # wall clock [s] when the connection was lost (or first tried)
    attempts: int = 0
    status: dict[str, Any] | None = None
    latest: dict[str, float] = field(default_factory=dict)
    history: dict[str, deque[float]] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)
    bus_load: float | None = None
    dropped: int = 0
    message: str = ""
    message_style: str = ""
    message_time: float = 0.0
    _counter_log: deque[tuple[float, dict[str, float]]] = field(default_factory=lambda: deque(maxlen=64))

    def __post_init__(self) -> None:
        self.reset_history()

    def reset_history(self) -> None:
        """Forget plots and rates (a new daemon has a new time base and new counters)."""
        n = max(2, round(self.window_s * self.telemetry_hz))
        self.history = {name: deque(maxlen=n) for name in HISTORY_FIELDS}
        self.latest = {}
        self.rates = {}
        self.bus_load = None
        self._counter_log.clear()

    # -- connection --------------------------------------------------------------------------

    def on_connected(self) -> None:
        """A connection to a daemon was made."""
        self.connected = True
        self.attempts = 0
        self.reset_history()

    def on_disconnected(self, reason: str, wall: float) -> None:
        """The daemon is unreachable; `wall` is the monitor's clock [s]."""
        if self.connected or self.attempts == 0:
            self.down_since = wall
            self.down_reason = reason
        self.connected = False
        self.last_attempt = reason
        self.attempts += 1
        self.status = None

    def say(self, text: str, style: str, wall: float) -> None:
        """Show `text` in the footer (the answer to the operator's last key)."""
        self.message, self.message_style, self.message_time = text, style, wall

    # -- data ------------------------------------------------------------------------------------

    def on_status(self, status: dict[str, Any]) -> None:
        """Take a status snapshot and update frame rates and the bus-load estimate."""
        self.status = status
        t = num(status.get("time"))
        if not math.isfinite(t):
            return
        counters: dict[str, float] = {}
        for name, path in RATE_COUNTERS.items():
            v = _dig(status, path)
            if v is not None:
                counters[name] = v
        node_ids = (status.get("bus") or {}).get("node_ids") or {}
        per_node = (status.get("frames") or {}).get("per_node") or {}
        for node in NODES:
            nid = node_ids.get(node)
            if nid is not None:
                counters[node] = float(per_node.get(str(nid), 0))
        log = self._counter_log
        if log and t < log[-1][0]:
            log.clear()  # daemon restarted underneath us
        log.append((t, counters))
        t0, c0 = log[0]
        for i in range(len(log) - 1, -1, -1):  # the newest entry at least RATE_WINDOW_S old
            if t - log[i][0] >= RATE_WINDOW_S:
                t0, c0 = log[i]
                while len(log) > 1 and log[0][0] < t0:
                    log.popleft()
                break
        dt = t - t0
        if dt <= 0:
            return
        self.rates = {k: (v - c0[k]) / dt for k, v in counters.items() if k in c0}
        bitrate = _dig(status, ("bus", "bitrate"))
        if bitrate and "host_tx" in self.rates and "rx_total" in self.rates:
            fps = self.rates["host_tx"] + self.rates["rx_total"]
            self.bus_load = fps * WORST_FRAME_BITS / bitrate

    def on_telemetry(self, batch: dict[str, Any], fields: tuple[str, ...] = TELEMETRY_FIELDS) -> None:
        """Append a subscription batch `{"telemetry": [[...], ...], "dropped": n}`."""
        self.dropped = int(batch.get("dropped") or 0)
        rows = batch.get("telemetry") or []
        if not rows:
            return
        index = {name: i for i, name in enumerate(fields)}
        hist = self.history
        cols = [(hist[name], index[name]) for name in HISTORY_FIELDS if name in index]
        for row in rows:
            for dq, i in cols:
                dq.append(num(row[i]))
        last = rows[-1]
        self.latest = {name: num(last[i]) for name, i in index.items()}

    def window_max(self, name: str) -> float:
        """Largest finite value of a history series in the window (nan if none)."""
        vals = [v for v in self.history.get(name, ()) if v == v]
        return max(vals) if vals else math.nan
