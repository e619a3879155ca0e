"""Board drivers: sequence-counter health, ages and the gear-side conversion."""

from __future__ import annotations

import math

import pytest

from sea_daemon.devices.boards import MotorDrive, SequenceTracker, SpringEncoder
from sea_daemon.protocol.messages import MotorFb, SpringFb


def test_sequence_tracker_counts_repeats_and_losses() -> None:
    dut = SequenceTracker()
    assert [dut.accept(s) for s in (254, 255, 0, 0, 0, 3)] == [True, True, True, False, False, True]
    assert (dut.samples, dut.repeats, dut.lost, dut.stuck_run) == (4, 2, 2, 0)


def test_repeated_sample_is_not_used_and_ages() -> None:
    dut = SpringEncoder()
    dut.on_sample(SpringFb(0.001, 0, 7), now=1.0)
    dut.on_sample(SpringFb(0.002, 0, 7), now=1.001)  # frozen sensor: same Seq
    assert dut.deflection == 0.001
    assert dut.age(1.002) == pytest.approx(0.002)
    assert dut.frame_age(1.002) == pytest.approx(0.001)
    assert dut.seq.stuck_run == 1
    assert SpringEncoder().age(0.0) == math.inf


def test_drive_converts_motor_side_to_output_side() -> None:
    dut = MotorDrive(gear_ratio=100.0, counts_per_turn=2000, torque_constant_motor=0.1, watchdog_ms=20)
    dut.on_feedback(MotorFb(2000, 62.8, 1), now=0.0)  # one motor turn
    assert dut.theta_m == pytest.approx(2 * math.pi / 100)
    cmd = dut.command(5.0, enable=True)
    assert cmd.torque_cmd == pytest.approx(0.05)  # motor side = output / N
    assert (cmd.enable, cmd.seq, cmd.watchdog_ms) == (1, 1, 20)
    assert dut.command(5.0, enable=True).seq == 2
    current = MotorDrive(100.0, 2000, 0.1, 20, mode="current").command(5.0, enable=True)
    assert (current.mode, current.current_cmd) == (1, pytest.approx(0.5))
