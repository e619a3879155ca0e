"""The routine aborts safely (zero torque, drive disabled, nothing written) with a clear reason."""

from __future__ import annotations

from pathlib import Path

import pytest
from calib_helpers import SIM_CONFIG, run_cli

from sea_daemon.calibration.report import write_outputs
from sea_daemon.calibration.rig import CalibrationAbort, LockstepRig
from sea_daemon.calibration.routine import (
    CalibrationResult,
    Reporter,
    calibration_config,
    plan_for,
    run_calibration,
)
from sea_daemon.config import Config, load_config
from sea_daemon.devices.actuator import Lifecycle
from sea_daemon.protocol.messages import DriveState, FaultCode
from sea_daemon.sim.faults import BusSilence, DriveFault, DropFrames, FaultEvent, FaultPlan, SensorBias


class Steps(Reporter):
    """Records the steps; optionally acts (Ctrl-C) once a step's motion is partly done."""

    def __init__(
        self, rig: LockstepRig | None = None, at: tuple[int, float] | None = None, raise_ki: bool = False
    ):
        self.rig, self.at, self.raise_ki = rig, at, raise_ki
        self.steps: list[int] = []

    def step(self, index: int, name: str, why: str) -> None:
        self.steps.append(index)

    def progress(self, fraction: float) -> None:
        if self.at and self.steps and self.steps[-1] == self.at[0] and fraction >= self.at[1]:
            if self.raise_ki:
                raise KeyboardInterrupt
            assert self.rig is not None
            self.rig.stop.set()  # what the CLI's SIGINT handler does


def _abort(
    tmp_path: Path, events: list[FaultEvent] = (), cfg: Config | None = None, **rep_kw: object
) -> tuple[CalibrationAbort, LockstepRig, Steps]:
    nominal = cfg or load_config(SIM_CONFIG)
    rig = LockstepRig(calibration_config(nominal), FaultPlan(events))
    rep = Steps(rig, **rep_kw)  # type: ignore[arg-type]
    written: list[CalibrationResult] = []

    def write(r: CalibrationResult) -> None:
        written.append(r)
        write_outputs(r, tmp_path)

    with pytest.raises(CalibrationAbort) as err:
        run_calibration(rig, nominal, plan=plan_for(nominal, quick=True), reporter=rep, write=write)
    assert written == []
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    # the actuator is safe: host inactive, drive not enabled, no torque applied
    assert rig.engine.actuator.state is not Lifecycle.ACTIVE
    assert rig.lockstep.sim.drive.state != DriveState.ENABLED
    assert rig.lockstep.sim.drive.motor_torque_motor == 0.0
    return err.value, rig, rep


def test_no_torque_sensor_aborts_before_enabling(tmp_path: Path) -> None:
    exc, rig, rep = _abort(tmp_path, [DropFrames("tsensor", 1.0)])
    assert "no torque sensor" in exc.reason and "node 4" in exc.reason
    assert rep.steps == [1]
    assert rig.lockstep.sim.drive.counters.valid > 0  # it talked to the drive, but never enabled it
    assert rig.engine.actuator.drive.drive_state == DriveState.DISABLED


@pytest.mark.parametrize(
    ("event", "words"),
    [
        (DropFrames("tsensor", 1.0, t0=2.0), "safety trip"),  # torque sensor lost mid-ramp
        (DriveFault(FaultCode.OVERCURRENT, t0=2.0), "DRIVE_FAULT"),
        (BusSilence(t0=2.0), "safety trip"),
    ],
)
def test_trip_mid_ramp_aborts(tmp_path: Path, event: FaultEvent, words: str) -> None:
    exc, _rig, rep = _abort(tmp_path, [event])
    assert words in exc.reason
    assert rep.steps == [1, 2]
    assert not exc.interrupted


def test_ctrl_c_aborts_cleanly(tmp_path: Path) -> None:
    exc, rig, rep = _abort(tmp_path, at=(2, 0.3))
    assert exc.interrupted and "interrupted" in exc.reason
    assert rep.steps == [1, 2]
    assert rig.elapsed < 6.0  # stopped within the ramps, not after them


def test_keyboard_interrupt_inside_a_step_aborts_cleanly(tmp_path: Path) -> None:
    exc, _, rep = _abort(tmp_path, at=(3, 0.2), raise_ki=True)
    assert exc.interrupted
    assert rep.steps == [1, 2, 3]


def test_poor_spring_fit_aborts(tmp_path: Path) -> None:
    """A torque sensor slipping by 1.5 N m for 3 s of the ramps: no fit to trust."""
    exc, _, rep = _abort(tmp_path, [SensorBias("tsensor", 1.5, t0=3.0, t1=6.0)])
    assert "spring fit too poor" in exc.reason
    assert rep.steps == [1, 2]


@pytest.mark.parametrize("as_json", [True, False])
def test_cli_abort_exit_code_and_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], as_json: bool
) -> None:
    faults = tmp_path / "faults.yaml"
    faults.write_text("- {kind: drop, board: tsensor, probability: 1.0}\n")
    out = tmp_path / "out"
    argv = [
        "calibrate",
        "--sim",
        "--quick",
        "--config",
        str(SIM_CONFIG),
        "--faults",
        str(faults),
        "--out",
        str(out),
    ]
    code, stdout = run_cli(argv + (["--json"] if as_json else []))
    assert code == 1
    err = capsys.readouterr().err
    assert "no torque sensor" in err and "nothing was written" in err
    if as_json:
        assert '"ok": false' in stdout and "no torque sensor" in stdout
    assert not out.exists()
