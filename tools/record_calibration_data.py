"""Record the simulated bench data the pure calibration-fit tests run on (run once, commit).

Runs the calibration's own profiles (tare, one ramp cycle, the excitation at +-preload) through
the daemon's engine against the simulated SEA in lockstep, from the shipped sim-miscalibrated.yaml,
and stores the measured columns exactly (encoder and sensor readings as integer counts) in
tests/data/calibration/sim_bench.npz with the simulator's true parameters as metadata.

    .venv/bin/python tools/record_calibration_data.py [--out tests/data/calibration/sim_bench.npz]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from sea_daemon.calibration.rig import LockstepRig
from sea_daemon.calibration.routine import (
    calibration_config,
    excitation_profile,
    plan_for,
    profile_rows,
    ramp_profile,
    tare_profile,
)
from sea_daemon.config import load_config, to_mapping
from sea_daemon.control.model import motor_encoder_step, spring_encoder_step
from sea_daemon.paths import SIM_CONFIG

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    """Record and write the data set."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(SIM_CONFIG))
    ap.add_argument("--out", default=str(ROOT / "tests" / "data" / "calibration" / "sim_bench.npz"))
    args = ap.parse_args()
    cfg = load_config(args.config)
    plan = dataclasses.replace(plan_for(cfg), ramp_cycles=1, tare_s=1.0)
    a = cfg.actuator
    q_m = motor_encoder_step(float(a.motor_encoder_counts_per_turn), a.gear_ratio)
    q_s = spring_encoder_step(a.spring_encoder_bits)
    rig = LockstepRig(calibration_config(cfg))
    records = {}
    try:
        rig.start()
        for name, profile in (
            ("tare", tare_profile(plan)),
            ("ramps", ramp_profile(plan)),
            ("exc_pos", excitation_profile(plan, 1.0, 1)),
            ("exc_neg", excitation_profile(plan, -1.0, 2)),
        ):
            records[name] = profile_rows(rig.run(profile))
    finally:
        rig.safe_stop()
        rig.close()
    arrays: dict[str, np.ndarray] = {}
    for name, cols in records.items():
        arrays[f"{name}_tau_ref"] = cols["tau_ref"].astype(np.float32)
        arrays[f"{name}_tau_cmd"] = cols["tau_cmd"].astype(np.float32)
        arrays[f"{name}_tau_sensor_mnm"] = np.round(cols["tau_sensor"] * 1000.0).astype(np.int16)
        arrays[f"{name}_theta_m_counts"] = np.round(cols["theta_m"] / q_m).astype(np.int32)
        arrays[f"{name}_theta_s_counts"] = np.round(cols["theta_s"] / q_s).astype(np.int32)
    meta = {
        "rate_hz": cfg.loop.rate_hz,
        "motor_quantum": q_m,
        "spring_quantum": q_s,
        "tsensor_quantum": 0.001,
        "plan": dataclasses.asdict(plan),
        "truth": to_mapping(cfg.sim),
        "nominal": to_mapping(cfg.actuator),
        "measurement_delay": 1,
        "source": "tools/record_calibration_data.py, lockstep engine + simulated SEA",
    }
    arrays["meta"] = np.array(json.dumps(meta))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    n = sum(v.size for k, v in arrays.items() if k != "meta")
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} kB, {n} values, {rig.elapsed:.1f} s simulated)")
    assert math.isfinite(rig.elapsed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
