"""Helpers of the simulator tests: unique virtual-bus channels and a minimal host-side peer.

`Host` is the simplest real peer: it encodes with the codec and talks through its own python-can
bus; it never touches the simulator except by calling `sim.step(now)` in lockstep.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
from typing import Any

import can

from sea_daemon.config import Config, load_config
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import DriveCmd, DriveMode, Message, Sync
from sea_daemon.sim.bench import SimulatedSea
from sea_daemon.sim.faults import FaultPlan

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "firmware_protocol" / "sea.dbc"
DT = 1e-3
_counter = itertools.count()


def unique_channel(tag: str = "sim") -> str:
    """A virtual-bus channel name no other test uses."""
    return f"{tag}-{os.getpid()}-{next(_counter)}"


def open_virtual(channel: str) -> can.BusABC:
    """A python-can `virtual` bus on `channel`, ignoring any ~/.canrc."""
    return can.Bus(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)


class Host:
    """A minimal host: sends typed messages through the codec, drains and decodes answers."""

    def __init__(self, bus: can.BusABC, codec: Codec) -> None:
        self.bus = bus
        self.codec = codec
        self.seq = 0
        self.counter = 0
        self.frames: list[can.Message] = []

    def send(self, msg: Message) -> None:
        """Encode and send one message."""
        fid, data = self.codec.encode(msg)
        self.send_raw(fid, data)

    def send_raw(self, fid: int, data: bytes) -> None:
        """Send raw bytes under frame id `fid`."""
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def drain_frames(self) -> list[can.Message]:
        """Every frame waiting on the host's bus."""
        out = []
        while (frame := self.bus.recv(0.0)) is not None:
            out.append(frame)
        self.frames.extend(out)
        return out

    def drain(self) -> list[Message]:
        """Every waiting frame the DBC knows, decoded."""
        known = self.codec.known_ids()
        return [
            self.codec.decode(f.arbitration_id, f.data)
            for f in self.drain_frames()
            if f.arbitration_id in known
        ]

    def command(
        self,
        torque_motor: float = 0.0,
        enable: int = 1,
        clear_fault: int = 0,
        watchdog_ms: int = 20,
        mode: int = DriveMode.TORQUE,
        current: float = 0.0,
        seq: int | None = None,
    ) -> DriveCmd:
        """Send a DRIVE_CMD with the next Seq (or `seq`)."""
        if seq is None:
            self.seq = (self.seq + 1) & 0xFF
            seq = self.seq
        cmd = DriveCmd(torque_motor, current, mode, enable, clear_fault, seq, watchdog_ms)
        self.send(cmd)
        return cmd

    def sync(self) -> None:
        """Send the cycle's SYNC."""
        self.send(Sync(self.counter & 0xFFFF))
        self.counter += 1

    def cycle(
        self, sim: SimulatedSea, now: float, torque_motor: float | None = 0.0, **kw: Any
    ) -> list[Message]:
        """One lockstep tick: drain, DRIVE_CMD (unless torque_motor is None), SYNC, sim.step."""
        got = self.drain()
        if torque_motor is not None:
            self.command(torque_motor, **kw)
        self.sync()
        sim.step(now)
        return got


class Rig:
    """A simulator and a host on one fresh virtual channel."""

    def __init__(
        self,
        config: Config | None = None,
        faults: FaultPlan | None = None,
        start_time: float = 0.0,
        **sim_kw: Any,
    ) -> None:
        self.channel = unique_channel()
        self.config = config or load_config()
        self.codec = load_codec()
        self.sim_bus = open_virtual(self.channel)
        self.host_bus = open_virtual(self.channel)
        self.sim = SimulatedSea(
            self.config, self.sim_bus, self.codec, faults, start_time=start_time, **sim_kw
        )
        self.host = Host(self.host_bus, self.codec)

    def close(self) -> None:
        """Shut both buses down."""
        self.sim_bus.shutdown()
        self.host_bus.shutdown()

    def enable(self, t: float = 0.0, cycles: int = 5) -> float:
        """Run the enable handshake from `t`; returns the next tick time."""
        for _ in range(cycles):
            self.host.cycle(self.sim, t, 0.0)
            t += DT
        return t


def config_with(**sim_overrides: Any) -> Config:
    """Default config with `sim.<key>` overrides."""
    return load_config(overrides={f"sim.{k}": v for k, v in sim_overrides.items()})
