"""Bus-load figure: frames and bits per control cycle and the load at 1 Mbit/s.

Computed from the DBC (`protocol.busload`: worst-case bit stuffing, every steady-state frame),
and cross-checked against the frames that actually cross the bus in a lockstep run of the real
engine and simulator.
"""

from __future__ import annotations

from typing import Any

from sea_daemon.config import Config
from sea_daemon.protocol.busload import bus_load
from sea_daemon.protocol.codec import load_codec
from sea_daemon.service.lockstep import Lockstep


def observed_frames_per_cycle(cfg: Config, cycles: int = 1000) -> float:
    """Frames sent plus received by the host per cycle, enabled, in lockstep."""
    with Lockstep(cfg) as ls:
        ls.bring_up()
        bus = ls.host_bus
        sent, received = bus.sent, bus.received
        ls.tick(cycles)
        return (bus.sent - sent + bus.received - received) / cycles


def measure(cfg: Config, bitrate: float = 1_000_000) -> dict[str, Any]:
    """The `bus_load` section at 1 kHz (and 2 kHz as an extra key)."""
    layouts = load_codec().layouts
    one = bus_load(layouts, 1000.0, bitrate)
    two = bus_load(layouts, 2000.0, bitrate)
    return {
        "frames_per_cycle": one.cycle_frames,
        "bits_per_cycle": one.cycle_bits,
        "load_at_1khz": one.load,
        "load_at_2khz": two.load,
        "bitrate": bitrate,
        "cycle_window_us": one.cycle_window_s * 1e6,
        "observed_frames_per_cycle": observed_frames_per_cycle(cfg),
        "basis": "DBC frames, worst-case bit stuffing, every steady-state message",
    }
