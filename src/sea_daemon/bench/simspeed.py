"""Lockstep speed: the real engine against the simulated SEA in virtual time, as a multiple of
real time (1 kHz control, the simulator's physics substeps between cycles).

`service.lockstep.Lockstep` is what tests, the demo, the paper reproduction and calibration
run: `Engine.cycle` then `SimulatedSea.step` per tick, frames crossing the in-process loopback
bus. Speed is simulated seconds over the CPU seconds of the thread running it (lockstep is one
thread, so that is what the code costs; not the process's CPU time, which also counts OpenBLAS
worker threads spinning after scipy's design calls); wall time, which also counts the time
other processes take the CPU on a shared machine, is reported beside it. `sim_only` is the
simulator against a trivial frame sender (no engine), the figure `tools/bench_sim.py` prints.
"""

from __future__ import annotations

import gc
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import can

from sea_daemon.bench.common import Mode
from sea_daemon.config import Config
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import DriveCmd, Sync
from sea_daemon.service.lockstep import Lockstep
from sea_daemon.sim.bench import SimulatedSea
from sea_daemon.sim.loopback import LoopbackBus


def lockstep_run(cfg: Config, seconds: float, torque: float = 2.0) -> dict[str, float]:
    """One Lockstep, enabled and holding `torque` [N m], run for `seconds` simulated seconds."""
    with Lockstep(cfg) as ls:
        ls.bring_up()
        ls.engine.do_set_torque(torque, seconds + 10.0)(ls.now)
        ls.tick(200)
        ticks = max(1, int(round(seconds / ls.period)))
        sim_s = ticks * ls.period
        c0, w0 = time.thread_time(), time.perf_counter()
        ls.tick(ticks)
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        # the split: each side's median per tick over a short extra stretch
        engine, sim, clock, period = ls.engine, ls.sim, ls.clock, ls.period
        pc = time.perf_counter
        n_split = min(ticks, 2000)
        te = [0.0] * n_split
        tsim = [0.0] * n_split
        for i in range(n_split):
            now = clock.now()
            t0 = pc()
            engine.cycle(now, period)
            t1 = pc()
            sim.step(now)
            tsim[i] = pc() - t1
            te[i] = t1 - t0
            clock.advance(period)
        if ls.engine.safety.latched is not None:
            raise RuntimeError(f"lockstep tripped during the benchmark: {ls.engine.safety.latched.name}")
    return {
        "x_cpu": sim_s / cpu if cpu > 0 else math.inf,
        "x_wall": sim_s / wall,
        "us_per_tick": cpu / ticks * 1e6,
        "engine_us": statistics.median(te) * 1e6,
        "sim_us": statistics.median(tsim) * 1e6,
    }


def sim_only_run(
    make_bus: Callable[[str], can.BusABC],
    config: Config,
    codec: Codec,
    seconds: float,
    rate_hz: float,
    channel: str,
) -> tuple[float, float, float, int]:
    """Simulator against a trivial frame sender (DRIVE_CMD + SYNC per tick, answers drained):
    (multiple of real time, mean and median sim time per simulated ms [us], frames received)."""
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
        gc_was = gc.isenabled()
        gc.disable()
        try:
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
        finally:
            if gc_was:
                gc.enable()
        mean = sum(step_times) * 1e6 / (seconds * 1000.0)  # us of step() per simulated ms
        median = statistics.median(step_times) * 1e6 / (dt * 1000.0)
        return seconds / wall, mean, median, received
    finally:
        sim_bus.shutdown()
        host_bus.shutdown()


def measure(mode: Mode, cfg: Config) -> dict[str, Any]:
    """The `lockstep_speed` section: medians over `mode.lockstep_repeat` fresh runs."""
    runs = [lockstep_run(cfg, mode.lockstep_s) for _ in range(mode.lockstep_repeat)]
    sim_only = [
        sim_only_run(LoopbackBus, cfg, load_codec(), mode.lockstep_s, 1000.0, f"bench-sim-only-{i}")[0]
        for i in range(mode.lockstep_repeat)
    ]

    def med(key: str) -> float:
        return float(statistics.median(r[key] for r in runs))

    return {
        "x_real_time": med("x_cpu"),
        "x_real_time_wall": med("x_wall"),
        "us_per_tick": med("us_per_tick"),
        "engine_us_per_tick_p50": med("engine_us"),
        "sim_us_per_tick_p50": med("sim_us"),
        "sim_only_x_real_time_wall": float(statistics.median(sim_only)),
        "simulated_s": mode.lockstep_s,
        "runs": mode.lockstep_repeat,
        "control_hz": 1000.0,
        "physics_hz": cfg.sim.physics_rate_hz,
        "bus": "in-process loopback (sim.loopback.LoopbackBus)",
    }
