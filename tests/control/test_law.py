"""The per-cycle law in closed loop with the small simulated bench (tests/control/simsea.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from simsea import simulate, sine

from sea_daemon.control.law import (
    Estimator,
    LawFlag,
    LawInputs,
    LawParams,
    law_init,
    law_step,
    make_law,
)
from sea_daemon.control.model import PAPER_MODEL, SeaModel
from sea_daemon.control.pd import PdParams

DT = 1e-3
M = PAPER_MODEL
FINE = {"motor_cpt": 1e9, "spring_bits": 40}


def step_ref(amp: float, t0: float = 0.1) -> object:
    return lambda t: amp if t >= t0 else 0.0


@pytest.mark.parametrize(("ff", "expected"), [(False, 3.0), (True, 6.0)])
def test_closed_loop_dc_gain_feedforward(ff: bool, expected: float) -> None:
    """Plain PD with Kp = 1 settles at half the reference; with feed-forward at all of it."""
    c = make_law(LawParams(estimator=Estimator.DFM, pd=PdParams(feedforward=ff)))
    r = simulate(c, step_ref(6.0), 1.0, model=M, dt=DT, offset_nm=0.0, **FINE)  # type: ignore[arg-type]
    assert np.mean(r.tau_true[-100:]) == pytest.approx(expected, abs=0.01)


def test_step_with_offset_dfm_keeps_error_tfob_settles() -> None:
    """docs/tfob-notes.md: DFM keeps about Kp/(1+Kp) x offset; TFOB at 1 Hz and above settles to zero."""
    errs = {}
    for est, fq in [(Estimator.DFM, 5.0), (Estimator.TFOB, 1.0), (Estimator.TFOB, 5.0)]:
        c = make_law(LawParams(estimator=est, omega_q=2 * math.pi * fq))
        r = simulate(c, step_ref(6.0), 5.0, model=M, dt=DT, offset_nm=1.0)  # type: ignore[arg-type]
        errs[(est, fq)] = abs(6.0 - float(np.mean(r.tau_true[-500:])))
    assert errs[(Estimator.DFM, 5.0)] == pytest.approx(0.5, abs=0.05)
    assert errs[(Estimator.TFOB, 1.0)] < 0.05
    assert errs[(Estimator.TFOB, 5.0)] < 0.05


def test_spring_measurement_step_rejected_by_tfob_better_with_higher_omega_q() -> None:
    """A +0.0005 rad step on theta_s: DFM follows it, TFOB rejects it, faster at higher omega_Q."""
    res = {}
    for est, fq in [(Estimator.DFM, 5.0), (Estimator.TFOB, 1.0), (Estimator.TFOB, 5.0)]:
        c = make_law(LawParams(estimator=est, omega_q=2 * math.pi * fq))
        r = simulate(
            c,
            lambda t: 0.0,
            2.0,
            model=M,
            dt=DT,
            offset_nm=0.0,
            theta_s_step=lambda t: 0.0005 if t >= 0.5 else 0.0,
        )
        window = (r.t >= 0.5) & (r.t < 2.0)
        res[(est, fq)] = float(np.sqrt(np.mean(r.tau_true[window] ** 2)))
    assert res[(Estimator.DFM, 5.0)] > 0.9  # ~ 0.5 x 2.475 Nm held
    assert res[(Estimator.TFOB, 5.0)] < res[(Estimator.TFOB, 1.0)] < res[(Estimator.DFM, 5.0)]


def test_raw_motor_side_inertia_diverges_in_closed_loop() -> None:
    """Gear-ratio mistake (pitfall 1): the law with motor-side J_m, B_m at 1 kHz blows up."""
    raw = SeaModel(gear_ratio=1.0)
    big = PdParams(tau_max=1e6)
    c = make_law(LawParams(model=raw, estimator=Estimator.DFM, pd=big, slew_rate=1e12))
    r = simulate(c, step_ref(1.0, 0.0), 0.05, model=raw, dt=DT, offset_nm=0.0, **FINE)  # type: ignore[arg-type]
    assert np.max(np.abs(r.tau_m)) > 1e3
    ok = make_law(LawParams(estimator=Estimator.DFM, pd=big, slew_rate=1e12))
    r = simulate(ok, step_ref(1.0, 0.0), 0.5, model=M, dt=DT, offset_nm=0.0, **FINE)  # type: ignore[arg-type]
    assert np.max(np.abs(r.tau_m)) < 30.0


def _switching_run(slew: float, switches: list[tuple[int, dict[str, object]]], n: float = 3.0):  # type: ignore[no-untyped-def]
    base = LawParams(estimator=Estimator.DFM, omega_q=2 * math.pi * 1.0, slew_rate=slew)
    table = [(0, make_law(base))]
    for k, change in switches:
        prev = table[-1][1]
        table.append((k, make_law(dataclasses.replace(prev.params, **change), prev)))

    def coeffs_at(k: int):  # type: ignore[no-untyped-def]
        cur = table[0][1]
        for k0, c in table:
            if k >= k0:
                cur = c
        return cur

    return simulate(coeffs_at, sine(4.0, 0.5), n, model=M, dt=DT, offset_nm=1.0)


SWITCHES: list[tuple[int, dict[str, object]]] = [
    (600, {"estimator": Estimator.TFOB}),
    (1200, {"omega_q": 2 * math.pi * 10.0}),
    (1800, {"pd": PdParams(kp=2.0, kd=0.02)}),
    (2400, {"estimator": Estimator.KALMAN}),
]


def test_slew_limit_bounds_every_command_change_through_switches() -> None:
    slew = 300.0
    r = _switching_run(slew, SWITCHES)
    assert np.max(np.abs(np.diff(r.tau_m))) <= slew * DT + 1e-12


def test_switching_is_bumpless_without_relying_on_the_slew_limit() -> None:
    r = _switching_run(1e9, SWITCHES)
    du = np.abs(np.diff(r.tau_m))
    flags = np.array([o.flags for o in r.out])
    for k, _ in SWITCHES:
        assert du[k - 1] < 1e-9  # the switch cycle repeats the last command exactly
        assert flags[k] & LawFlag.TRANSFER_ACTIVE
    # the transfer offset then decays (transfer_time 0.05 s): gone before the next switch
    assert not flags[590] & LawFlag.TRANSFER_ACTIVE
    # and the estimates that were not switched stay continuous (omega_Q change at 1200)
    tfob = np.array([o.tau_tfob for o in r.out])
    jumps = np.abs(np.diff(tfob))
    assert jumps[1199] <= 3.0 * np.max(jumps[1000:1199]) + 1e-12


def test_switch_moment_has_a_real_bump_to_absorb() -> None:
    """Control for the test above: at the DFM -> TFOB switch the two estimates differ by the
    offset, so a naive switch would jump by about Kp x that (plus a derivative kick)."""
    r = _switching_run(1e9, SWITCHES[:1], n=0.7)
    o = r.out[600]
    assert abs(o.tau_dfm - o.tau_tfob) > 0.3
    assert o.tau_hat == o.tau_tfob


def test_invalid_input_holds_last_command_and_state() -> None:
    c = make_law(LawParams())
    s = law_init(c, 0.0, 0.0, 0.0, tau_m_applied=1.5)
    s2, out = law_step(c, s, LawInputs(0.001, math.nan, 0.0, math.nan, 0.0))
    assert s2 is s
    assert out.tau_m == 1.5
    assert out.flags == LawFlag.INPUT_INVALID


def test_sensor_estimator_and_fallback() -> None:
    c = make_law(LawParams(estimator=Estimator.SENSOR, slew_rate=1e9))
    s = law_init(c, 0.0, 0.0, 0.0)
    s, out = law_step(c, s, LawInputs(0.001, 0.0, 0.0, 0.7, 0.0))
    assert out.tau_hat == 0.7 and out.estimator == Estimator.SENSOR
    assert out.flags & LawFlag.SENSOR_PRESENT
    s, out = law_step(c, s, LawInputs(0.002, 0.0, 0.0, math.nan, 0.0))
    assert out.estimator == Estimator.TFOB
    assert out.flags & LawFlag.SENSOR_FALLBACK and out.flags & LawFlag.TRANSFER_ACTIVE
    assert out.tau_hat == out.tau_tfob


def test_law_is_pure() -> None:
    c = make_law(LawParams(pd=PdParams(ki=2.0, tau_d=0.002), velocity_tau=0.001))
    s = law_init(c, 0.0, 0.001, 0.0002)
    inp = LawInputs(0.001, 0.0011, 0.00021, math.nan, 2.0)
    assert law_step(c, s, inp) == law_step(c, s, inp)


def test_outputs_are_plain_floats() -> None:
    c = make_law(LawParams())
    s = law_init(c, 0.0, 0.0, 0.0)
    s, out = law_step(c, s, LawInputs(0.001, 1e-5, 1e-5, math.nan, 1.0))
    for name in ("tau_m", "tau_hat", "tau_dfm", "tau_mdob", "tau_tfob", "tau_kalman", "omega_m"):
        assert type(getattr(out, name)) is float, name
    assert type(s.tau_m) is float


def test_feedback_delay_pairs_the_samples_with_the_command_held_while_they_were_taken() -> None:
    """feedback_delay=1: the observers get the command before the last one (hand sequence)."""
    from sea_daemon.control.estimators import tfob_step

    for delay in (0, 1):
        c = make_law(LawParams(dt=DT, estimator=Estimator.DFM, feedback_delay=delay))
        s = law_init(c, 0.0, 0.0, 0.0)
        cmds = []
        for k in range(1, 6):
            prev = s
            s, o = law_step(c, s, LawInputs(k * DT, 1e-5 * k, 2e-4, math.nan, 3.0))
            cmds.append(o.tau_m)
            produced = prev.tau_m if delay == 0 else prev.tau_m_prev
            _, mdob, tfob = tfob_step(c.obs, prev.obs, produced, o.omega_m, o.tau_dfm)
            assert (o.tau_mdob, o.tau_tfob) == (mdob, tfob)
            assert s.tau_m_prev == prev.tau_m
        assert len(set(cmds)) > 1  # the commands differ, so the pairing is really tested


def test_matched_velocity_filter_keeps_the_tfob_unbiased_at_20_hz() -> None:
    """With the velocity low-pass F matched on the torque and DFM paths, TFOB = tau + (1 - Q F)
    (DFM error): no bias from the motor dynamics even at 20 Hz, where F alone would cost ~0.5 Nm."""
    rmse = {}
    for tau_v in (0.0, 1.0 / (2 * math.pi * 100)):
        c = make_law(LawParams(dt=DT, estimator=Estimator.DFM, velocity_tau=tau_v))
        r = simulate(c, sine(3.0, 20.0), 1.0, model=M, dt=DT, offset_nm=0.0, **FINE)  # type: ignore[arg-type]
        rmse[tau_v > 0] = r.rmse("tau_tfob", skip=0.5)
        assert r.rmse("tau_mdob", skip=0.5) > 0.3  # the mDOB alone is Q (F) tau: the check has teeth
    # what is left is the sampling (the mDOB sees the interval, the DFM the instant), not F
    assert rmse[True] < 0.1
    assert abs(rmse[True] - rmse[False]) < 0.02


def test_velocity_filter_removes_the_slew_limit_cycle() -> None:
    """Holding 2 Nm with TFOB 5 Hz and a 2000-count encoder: raw velocity limit-cycles through
    the 4000 Nm/s slew limit; the default 100 Hz matched filter does not."""
    out = {}
    for hz in (0.0, 100.0):
        tau_v = 1.0 / (2 * math.pi * hz) if hz else 0.0
        c = make_law(LawParams(dt=DT, slew_rate=4000.0, velocity_tau=tau_v))
        r = simulate(c, step_ref(2.0, 0.05), 1.5, model=M, dt=DT, offset_nm=1.0, offset_width_nm=0.3)  # type: ignore[arg-type]
        out[hz] = float(np.std(r.tau_true[r.t > 0.7]))
    assert out[0.0] > 0.2
    assert out[100.0] < 0.05
