"""`python -m sea_daemon.protocol`: the frames of one control cycle and the computed bus load.

Prints DRIVE_CMD, SYNC, MOTOR_FB, SPRING_FB and TORQUE_FB built from example physical values,
each with id, DLC, data bytes and the values decoded back from those bytes (a rich table), then
the worst-case bus load; `--json` prints the same as one JSON document for scripts.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from rich.console import Console
from rich.table import Table

from sea_daemon.protocol.busload import bus_load
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import (
    DriveCmd,
    DriveMode,
    Message,
    MotorFb,
    SpringFb,
    SpringStatus,
    Sync,
    TorqueFb,
    TorqueStatus,
)


def example_cycle(seq: int = 42) -> list[Message]:
    """One cycle's frames, in bus order of sending: command, SYNC, then the three answers."""
    return [
        DriveCmd(0.0495, 0.0, int(DriveMode.TORQUE), 1, 0, seq, 20),
        Sync(seq),
        MotorFb(123_456, -12.5, seq),
        SpringFb(0.001, int(SpringStatus.OK), seq),
        TorqueFb(4.95, int(TorqueStatus.OK), seq),
    ]


def cycle_dump(codec: Codec, rate_hz: float, bitrate: float) -> dict[str, Any]:
    """Frames of one cycle (encoded, then decoded back) and the bus load, as plain data."""
    frames = []
    for msg in example_cycle():
        frame_id, data = codec.encode(msg)
        decoded = codec.decode(frame_id, data)
        frames.append(
            {
                "name": codec.name_of(frame_id),
                "id": frame_id,
                "dlc": len(data),
                "data": data.hex(),
                "values": decoded._asdict(),
            }
        )
    load = bus_load(codec.layouts, rate_hz, bitrate)
    return {
        "protocol_version": list(codec.protocol_version),
        "node_ids": codec.node_ids,
        "frames": frames,
        "bus_load": {
            "control_rate_hz": load.control_rate_hz,
            "bitrate": load.bitrate,
            "frames_per_cycle": load.cycle_frames,
            "bits_per_cycle": load.cycle_bits,
            "bits_per_s": load.bits_per_s,
            "load": load.load,
            "cycle_window_s": load.cycle_window_s,
            "fits": load.fits,
        },
    }


def _value(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def render(dump: dict[str, Any], console: Console) -> None:
    """Print the dump as a rich table and a bus-load line."""
    major, minor = dump["protocol_version"]
    table = Table(title=f"One control cycle, protocol {major}.{minor}")
    for col, justify in (("message", "left"), ("id", "right"), ("DLC", "right")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    table.add_column("data (hex)", style="cyan")
    table.add_column("decoded values")
    for f in dump["frames"]:
        values = ", ".join(f"{k}={_value(v)}" for k, v in f["values"].items())
        spaced = " ".join(f["data"][i : i + 2] for i in range(0, len(f["data"]), 2))
        table.add_row(f["name"], f"0x{f['id']:03X}", str(f["dlc"]), spaced, values)
    console.print(table)
    b = dump["bus_load"]
    verdict = "fits" if b["fits"] else "does NOT fit"
    console.print(
        f"Bus load (worst-case stuffing) at {b['control_rate_hz']:g} Hz, "
        f"{b['bitrate'] / 1e6:g} Mbit/s: {b['frames_per_cycle']} frames, {b['bits_per_cycle']} "
        f"bits per cycle, {b['bits_per_s']:,.0f} bit/s = {100 * b['load']:.2f} % ({verdict})"
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m sea_daemon.protocol`."""
    parser = argparse.ArgumentParser(prog="python -m sea_daemon.protocol", description=__doc__)
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    parser.add_argument("--bitrate", type=float, default=1_000_000, help="CAN bitrate [bit/s]")
    parser.add_argument("--dbc", default=None, help="DBC file (default: the package's sea.dbc)")
    args = parser.parse_args(argv)
    if args.rate <= 0 or args.bitrate <= 0:
        parser.error("--rate and --bitrate must be positive")
    dump = cycle_dump(load_codec(args.dbc), args.rate, args.bitrate)
    if args.json:
        json.dump(dump, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        render(dump, Console())
    return 0


if __name__ == "__main__":
    sys.exit(main())
