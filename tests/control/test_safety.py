"""Safety checks: every condition trips with its reason, latching, refused and accepted clear."""

from __future__ import annotations

import math

import pytest

from sea_daemon.control.safety import (
    SafetyInputs,
    SafetyLimits,
    SafetyState,
    TripReason,
    active_condition,
    clear,
    safety_init,
    safety_step,
)

LIM = SafetyLimits()


def nominal(**kw: object) -> SafetyInputs:
    base = SafetyInputs(
        tau_cmd=1.0,
        tau_cmd_prev=0.9,
        saturated=False,
        theta_s=0.0002,
        omega_m=0.5,
        theta_out=0.0,
        current=1.0,
        ages=(0.001, 0.001, 0.001, math.nan),
        seqs=(1, 1, 1),
        drive_fault=False,
        bus_error=False,
        bus_off=False,
        tau_dfm=1.0,
        tau_hat=1.0,
        tau_sensor=math.nan,
        overrun=False,
        command_age=0.01,
    )
    return base._replace(**kw)


def run(inputs: list[SafetyInputs], s: SafetyState | None = None) -> tuple[SafetyState, object]:
    s = s or safety_init(3)
    reason = None
    for k, x in enumerate(inputs):
        x = x._replace(seqs=tuple(q + k for q in x.seqs)) if x.seqs == (1, 1, 1) else x
        s, reason = safety_step(LIM, s, x)
    return s, reason


def test_codes_are_stable() -> None:
    assert TripReason.COMMAND_NOT_FINITE == 10
    assert TripReason.SAMPLE_STALE == 30
    assert TripReason.BUS_OFF == 42
    assert TripReason.ESTIMATE_SENSOR_DISAGREE == 51
    assert TripReason.COMMAND_EXPIRED == 61
    assert len({int(r) for r in TripReason}) == len(TripReason)


def test_nominal_cycles_do_not_trip() -> None:
    s, reason = run([nominal()] * 50)
    assert reason is None and s.latched is None


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"tau_cmd": math.nan}, TripReason.COMMAND_NOT_FINITE),
        ({"tau_cmd": 23.0, "tau_cmd_prev": 23.0}, TripReason.TORQUE_COMMAND_LIMIT),
        ({"tau_cmd": 4.0, "tau_cmd_prev": 1.0}, TripReason.TORQUE_SLEW_LIMIT),
        ({"theta_s": -0.005}, TripReason.SPRING_DEFLECTION_LIMIT),
        ({"omega_m": 16.0}, TripReason.MOTOR_VELOCITY_LIMIT),
        ({"theta_out": 3.2}, TripReason.OUTPUT_POSITION_WINDOW),
        ({"current": -11.0}, TripReason.DRIVE_CURRENT_LIMIT),
        ({"ages": (0.001, 0.006, 0.001, math.nan)}, TripReason.SAMPLE_STALE),
        ({"ages": (math.inf, 0.001, 0.001, math.nan)}, TripReason.SAMPLE_STALE),
        ({"ages": (0.001, 0.001, 0.001, 0.01)}, TripReason.SAMPLE_STALE),
        ({"drive_fault": True}, TripReason.DRIVE_FAULT),
        ({"bus_error": True}, TripReason.BUS_ERROR),
        ({"bus_off": True, "bus_error": True}, TripReason.BUS_OFF),
        ({"command_age": 0.2}, TripReason.COMMAND_EXPIRED),
    ],
)
def test_instant_conditions(change: dict[str, object], reason: TripReason) -> None:
    s, got = safety_step(LIM, safety_init(3), nominal(**change))
    assert got is reason
    assert s.latched is reason


def test_sensor_absent_skips_disagreement_checks() -> None:
    _, reason = run([nominal(tau_dfm=10.0, tau_hat=10.0)] * 100)
    assert reason is None


def test_dfm_sensor_disagreement_needs_persistence() -> None:
    bad = nominal(tau_dfm=5.0, tau_hat=1.0, tau_sensor=1.0)
    s, reason = run([bad] * LIM.disagree_cycles)
    assert reason is None
    s, reason = run([bad], s)
    assert reason is TripReason.DFM_SENSOR_DISAGREE


def test_estimate_sensor_disagreement() -> None:
    bad = nominal(tau_dfm=1.0, tau_hat=3.5, tau_sensor=1.0)
    _, reason = run([bad] * (LIM.disagree_cycles + 1))
    assert reason is TripReason.ESTIMATE_SENSOR_DISAGREE


def test_stuck_sequence_counter() -> None:
    s = safety_init(3)
    reason = None
    for k in range(LIM.seq_stuck_cycles + 1):
        s, reason = safety_step(LIM, s, nominal(seqs=(k, 7, k)))
        if k < LIM.seq_stuck_cycles:
            assert reason is None
    assert reason is TripReason.SEQUENCE_STUCK


def test_consecutive_overruns_only() -> None:
    pattern = [nominal(overrun=True)] * (LIM.overrun_max - 1) + [nominal()]
    _, reason = run(pattern * 5)
    assert reason is None
    _, reason = run([nominal(overrun=True)] * LIM.overrun_max)
    assert reason is TripReason.LOOP_OVERRUNS


def test_saturated_too_long() -> None:
    lim = SafetyLimits(saturation_max_cycles=3)
    s = safety_init(0)
    reasons = []
    for _ in range(3):
        s, r = safety_step(lim, s, nominal(saturated=True, seqs=()))
        reasons.append(r)
    assert reasons == [None, None, TripReason.TORQUE_SATURATED_TOO_LONG]


def test_latched_until_clear_and_condition_gone() -> None:
    s, reason = safety_step(LIM, safety_init(3), nominal(drive_fault=True, seqs=(0, 0, 0)))
    assert reason is TripReason.DRIVE_FAULT
    # condition gone: still latched; a later different condition does not replace the first
    s, reason = safety_step(LIM, s, nominal(seqs=(1, 1, 1), bus_error=True))
    assert reason is TripReason.DRIVE_FAULT
    # clear refused while a condition is present, with that reason; state unchanged
    s2, refused = clear(LIM, s, nominal(bus_error=True))
    assert refused is TripReason.BUS_ERROR
    assert s2.latched is TripReason.DRIVE_FAULT
    s2, refused = clear(LIM, s, nominal(drive_fault=True))
    assert refused is TripReason.DRIVE_FAULT
    # condition gone and clear called: running again
    s, reason = safety_step(LIM, s, nominal(seqs=(2, 2, 2)))
    assert reason is TripReason.DRIVE_FAULT
    s, refused = clear(LIM, s, nominal(seqs=(3, 3, 3)))
    assert refused is None and s.latched is None
    s, reason = safety_step(LIM, s, nominal(seqs=(3, 3, 3)))
    assert reason is None


def test_clear_refused_while_counter_condition_persists() -> None:
    s, reason = run([nominal(overrun=True)] * LIM.overrun_max)
    assert reason is TripReason.LOOP_OVERRUNS
    _, refused = clear(LIM, s, nominal())
    assert refused is TripReason.LOOP_OVERRUNS
    s, _ = safety_step(LIM, s, nominal(seqs=(50, 50, 50)))  # a good cycle resets the count
    s, refused = clear(LIM, s, nominal())
    assert refused is None and s.latched is None


def test_active_condition_priority() -> None:
    x = nominal(tau_cmd=math.inf, bus_off=True, drive_fault=True)
    assert active_condition(LIM, safety_init(3), x) is TripReason.COMMAND_NOT_FINITE
