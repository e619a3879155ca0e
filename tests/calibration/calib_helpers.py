"""Shared data of the calibration tests: the recorded bench, the end-to-end run, simulated sweeps."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sea_daemon.config import SHARED_MACHINE_OVERRIDES, Config, load_config
from sea_daemon.paths import SIM_CONFIG
from sea_daemon.profiles import Profile, Segment
from sea_daemon.service.lockstep import Lockstep, rows_to_columns

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "config" / "calibration" / "cpea-sim-01.yaml"
BENCH = ROOT / "tests" / "data" / "calibration" / "sim_bench.npz"
#: The recommender's reference set: sines at these frequencies [Hz] x amplitudes [N m].
REF_CASES = [(f, a) for f in (0.2, 0.5, 1.0) for a in (2.0, 4.0, 6.0)]
#: Soft real-time settings for a daemon in a shared test machine (as tests/service/test_api.py).
SOFT_RT = dict(SHARED_MACHINE_OVERRIDES)

Columns = dict[str, np.ndarray[Any, Any]]


@dataclasses.dataclass
class Bench:
    """The recorded simulator bench: tare, ramps, excitation at +-preload; truth and nominal."""

    records: dict[str, Columns]
    meta: dict[str, Any]

    @property
    def truth(self) -> dict[str, Any]:
        return dict(self.meta["truth"])

    @property
    def nominal(self) -> dict[str, Any]:
        return dict(self.meta["nominal"])


def load_bench(path: Path = BENCH) -> Bench:
    """Decode tests/data/calibration/sim_bench.npz (tools/record_calibration_data.py) into SI."""
    raw = np.load(path)
    meta = json.loads(str(raw["meta"]))
    records: dict[str, Columns] = {}
    for name in ("tare", "ramps", "exc_pos", "exc_neg"):
        records[name] = {
            "tau_ref": raw[f"{name}_tau_ref"].astype(np.float64),
            "tau_cmd": raw[f"{name}_tau_cmd"].astype(np.float64),
            "tau_sensor": raw[f"{name}_tau_sensor_mnm"].astype(np.float64) / 1000.0,
            "theta_m": raw[f"{name}_theta_m_counts"].astype(np.float64) * meta["motor_quantum"],
            "theta_s": raw[f"{name}_theta_s_counts"].astype(np.float64) * meta["spring_quantum"],
        }
    return Bench(records, meta)


def loading(tau_ref: np.ndarray[Any, Any], delay: int = 1) -> np.ndarray[Any, Any]:
    """+1/-1 while the reference rises/falls (0 holding), delayed to the measurement rows."""
    d = np.sign(np.gradient(tau_ref))
    return np.concatenate([np.zeros(delay), d[:-delay]]) if delay else d


def run_cli(argv: list[str]) -> tuple[int, str]:
    """`sea ARGV` in this process; returns (exit code, stdout)."""
    from sea_daemon.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(argv)
    return code, buf.getvalue()


def with_control(cfg: Config, **changes: Any) -> Config:
    """`cfg` with control-section changes."""
    return dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **changes))


def record(cfg: Config, segments: list[Segment]) -> Columns:
    """Every telemetry row (from before bring-up) of one profile run in lockstep."""
    with Lockstep(cfg) as ls:
        cursor = ls.engine.telemetry.cursor(from_now=False)
        ls.bring_up()
        ls.run_profile(Profile("test", "", tuple(segments)))
        return rows_to_columns(cursor.read())


def sweep_segments() -> list[Segment]:
    """0.5 s at zero, then one period of each reference sine of the recommender."""
    return [Segment("hold", {"duration": 0.5, "value": 0.0})] + [
        Segment("sine", {"duration": 1.0 / f, "amplitude": a, "frequency": f}) for f, a in REF_CASES
    ]


def case_weighted_rmse(cols: Columns, estimate: np.ndarray[Any, Any], k0: int) -> float:
    """RMSE [N m] of `estimate` (rows k0..) vs the torque sensor, each reference case weighted
    equally, as the recommender averages them."""
    pc = cols["profile_cycle"][k0:]
    err = estimate - cols["tau_sensor"][k0:]
    bounds = 500 + np.cumsum([0] + [int(round(1000.0 / f)) for f, _ in REF_CASES])
    mse = [float(np.mean(err[(pc >= bounds[i]) & (pc < bounds[i + 1])] ** 2)) for i in range(len(REF_CASES))]
    return math.sqrt(float(np.mean(mse)))


@pytest.fixture(scope="session")
def bench() -> Bench:
    """The recorded simulator bench."""
    return load_bench()


@dataclasses.dataclass
class EndToEnd:
    """One `sea calibrate --sim --json` run from the miscalibrated nominal config."""

    code: int
    summary: dict[str, Any]
    out: Path
    nominal: Config
    truth: dict[str, float]


@pytest.fixture(scope="session")
def e2e(tmp_path_factory: pytest.TempPathFactory) -> EndToEnd:
    """The full calibration on the simulator, once per session (the routine's done-when run)."""
    out = tmp_path_factory.mktemp("calibration")
    code, stdout = run_cli(["calibrate", "--sim", "--json", "--config", str(SIM_CONFIG), "--out", str(out)])
    nominal = load_config(SIM_CONFIG)
    sim = nominal.sim
    truth = {
        "K_s": sim.spring_stiffness,
        "J_m": sim.motor_inertia_motor,
        "B_m": sim.motor_damping_motor,
        "offset": sim.mech_offset,
        "offset_width": sim.mech_offset_width,
    }
    return EndToEnd(code, json.loads(stdout) if code == 0 else {"stdout": stdout}, out, nominal, truth)
