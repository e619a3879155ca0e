"""Lockstep speed of the simulated SEA for 1 kHz control, with its physics substeps.

A trivial host-side frame sender (the codec, no controller) sends DRIVE_CMD + SYNC per tick,
steps the simulator, then drains the answers. Prints the speed as a multiple of real time and the
simulator's own CPU time per simulated second, for the in-process loopback bus and for
python-can's `virtual` bus (which deep-copies every frame).

    .venv/bin/python tools/bench_sim.py [--seconds 5] [--rate 1000] [--nonlinear]
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time
from collections.abc import Callable

import can

from sea_daemon.config import Config, load_config
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import DriveCmd, Sync
from sea_daemon.sim.bench import SimulatedSea
from sea_daemon.sim.loopback import LoopbackBus


def _virtual(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)


def run(
    make_bus: Callable[[str], can.BusABC],
    config: Config,
    codec: Codec,
    seconds: float,
    rate_hz: float,
    channel: str,
) -> tuple[float, float, float, int]:
    """(multiple of real time, mean and median sim time per step [us], frames the host got)."""
    sim_bus, host_bus = make_bus(channel), make_bus(channel)
    try:
        sim = SimulatedSea(config, sim_bus, codec)
        cmd_id, sync_id = codec.frame_id_of("DRIVE_CMD"), codec.frame_id_of("SYNC")
        enc_cmd = codec.codec_for("DRIVE_CMD").encode
        enc_sync = codec.codec_for("SYNC").encode
        decode = codec.decode
        send, recv = host_bus.send, host_bus.recv
        dt = 1.0 / rate_hz
        ticks = int(seconds * rate_hz)
        received = 0
        step_times = [0.0] * ticks
        clock = time.perf_counter
        gc.disable()
        wall0 = time.perf_counter()
        for k in range(ticks):
            now = k * dt
            while (frame := recv(0.0)) is not None:
                decode(frame.arbitration_id, frame.data)
                received += 1
            torque = 0.05 * math.sin(2.0 * math.pi * 2.0 * now)
            cmd = DriveCmd(torque, 0.0, 0, 1, 0, k & 0xFF, 20)
            send(can.Message(arbitration_id=cmd_id, data=enc_cmd(cmd), is_extended_id=False))
            data = enc_sync(Sync(k & 0xFFFF))
            send(can.Message(arbitration_id=sync_id, data=data, is_extended_id=False))
            c0 = clock()  # single thread: wall time inside step() is its CPU time (plus stalls)
            sim.step(now)
            step_times[k] = clock() - c0
        wall = time.perf_counter() - wall0
        gc.enable()
        mean = sum(step_times) * 1e6 / (seconds * 1000.0)  # us of step() per simulated ms
        median = statistics.median(step_times) * 1e6 / (dt * 1000.0)
        return seconds / wall, mean, median, received
    finally:
        sim_bus.shutdown()
        host_bus.shutdown()


def main() -> None:
    """Parse arguments, run each bus a few times, print medians."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    ap.add_argument("--repeat", type=int, default=3, help="runs per bus (median reported)")
    ap.add_argument("--nonlinear", action="store_true", help="Coulomb friction + backlash (per-substep path)")
    args = ap.parse_args()
    overrides = {"sim.coulomb_friction_motor": 0.005, "sim.backlash": 1e-4} if args.nonlinear else {}
    config = load_config(overrides=overrides)
    codec = load_codec()
    substeps = config.sim.physics_rate_hz / args.rate
    print(
        f"lockstep {args.rate:g} Hz control, physics {config.sim.physics_rate_hz:g} Hz "
        f"({substeps:g} substeps per period, {'nonlinear' if args.nonlinear else 'linear'} plant), "
        f"{args.seconds:g} s simulated per run"
    )
    for name, make in (("loopback", LoopbackBus), ("virtual", _virtual)):
        results = [
            run(make, config, codec, args.seconds, args.rate, f"bench-{name}-{i}") for i in range(args.repeat)
        ]
        speeds = sorted(r[0] for r in results)
        mean = statistics.median(r[1] for r in results)
        median = statistics.median(r[2] for r in results)
        print(
            f"  {name:8s} bus: {statistics.median(speeds):5.1f} x real time "
            f"(runs {speeds[0]:.1f} to {speeds[-1]:.1f}); sim share per simulated ms: "
            f"{median:.1f} us median step, {mean:.1f} us mean incl. stalls "
            f"({mean:.1f} ms per simulated s); host got {results[0][3]} frames"
        )


if __name__ == "__main__":
    main()
