"""Lockstep speed of the simulated SEA for 1 kHz control, with its physics substeps.

A trivial host-side frame sender (the codec, no controller) sends DRIVE_CMD + SYNC per tick,
steps the simulator, then drains the answers. Prints the speed as a multiple of real time and the
simulator's own CPU time per simulated second, for the in-process loopback bus and for
python-can's `virtual` bus (which deep-copies every frame). The same measurement is part of
`sea bench` (`sea_daemon.bench.simspeed`, which also times the real engine in lockstep).

    .venv/bin/python tools/bench_sim.py [--seconds 5] [--rate 1000] [--nonlinear]
"""

from __future__ import annotations

import argparse
import statistics

import can

from sea_daemon.bench.simspeed import sim_only_run
from sea_daemon.config import load_config
from sea_daemon.protocol.codec import load_codec
from sea_daemon.sim.loopback import LoopbackBus


def _virtual(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)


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
            sim_only_run(make, config, codec, args.seconds, args.rate, f"bench-{name}-{i}")
            for i in range(args.repeat)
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
