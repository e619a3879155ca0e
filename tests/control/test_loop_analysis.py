"""The sampled-loop model against the law it describes, and the TFOB-PD oscillation criteria."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal
from simsea import plant_matrices

from sea_daemon.control.law import Estimator, LawCoeffs, LawInputs, LawParams, law_init, law_step, make_law
from sea_daemon.control.loop_analysis import (
    analyze,
    closed_loop_poles,
    count_kick,
    kick_limited_omega_q,
    loop_model,
    slew_equivalent_gain,
    tf_freq,
)
from sea_daemon.control.model import PAPER_MODEL, closed_loop, motor_encoder_step

DT = 1e-3
HZ = 2.0 * math.pi


def _params(**kw: object) -> LawParams:
    """The engine's law: 1 kHz, slew 4000 Nm/s, samples read one cycle after they are taken."""
    base = LawParams(dt=DT, slew_rate=4000.0, feedback_delay=1)
    return dataclasses.replace(base, **kw)  # type: ignore[arg-type]


def _delayed_loop(c: LawCoeffs, ref: np.ndarray) -> np.ndarray:
    """The law against the exact ZOH plant (no quantization), samples one cycle old as in the
    daemon; returns the spring torque at every cycle's start."""
    a, b = plant_matrices(PAPER_MODEL, DT)
    K = PAPER_MODEL.K_s
    th = w = 0.0
    meas = 0.0
    s = law_init(c, 0.0, 0.0, 0.0)
    out = np.empty(ref.size)
    for k in range(ref.size):
        out[k] = K * th
        s, o = law_step(c, s, LawInputs(k * DT, meas, meas, math.nan, float(ref[k])))
        meas = th  # the SYNC sample of this cycle, read in the next one
        u = o.tau_m
        th, w = a[0] * th + a[1] * w + b[0] * u, a[2] * th + a[3] * w + b[1] * u
    return out


@pytest.mark.parametrize("est", [Estimator.DFM, Estimator.TFOB])
@pytest.mark.parametrize("vel_hz", [0.0, 100.0])
def test_sampled_model_is_the_law_step_response(est: Estimator, vel_hz: float) -> None:
    """A 0.5 Nm step through law_step equals lfilter of the model's r -> tau (linear range)."""
    tau_v = 1.0 / (HZ * vel_hz) if vel_hz else 0.0
    c = make_law(_params(estimator=est, velocity_tau=tau_v, slew_rate=1e9))
    ref = np.full(600, 0.5)
    ref[:5] = 0.0
    sim = _delayed_loop(c, ref)
    lm = loop_model(c)
    model = signal.lfilter(lm.ref_to_torque[0], lm.ref_to_torque[1], ref)
    assert np.max(np.abs(sim - model)) < 1e-5  # both: tau(t_n) for r[n], 20 ppm of the step
    assert model[-1] == pytest.approx(0.5, rel=1e-3)  # feed-forward: no steady-state error


def test_sampled_model_tends_to_the_continuous_p_cl() -> None:
    """At low frequency the sampled P_cl equals the paper's continuous P_cl with feed-forward."""
    c = make_law(_params(estimator=Estimator.DFM))
    f = np.array([0.5, 1.0, 2.0, 5.0])
    _, h = signal.freqresp(closed_loop(PAPER_MODEL), HZ * f)
    hz = tf_freq(loop_model(c).ref_to_torque, f, DT)  # r[n] -> tau(t_n)
    assert np.max(np.abs(np.abs(hz) - np.abs(h)) / np.abs(h)) < 0.01


def test_correct_pairing_keeps_the_dfm_margins_and_the_old_one_halves_them() -> None:
    c = make_law(_params())
    good = analyze(c)
    wrong = analyze(c, pairing_delay=1)  # the sample of cycle n-1 with the command of cycle n-1
    dfm = analyze(make_law(_params(estimator=Estimator.DFM)))
    assert good.gain_margin == pytest.approx(dfm.gain_margin, rel=0.03)
    assert good.phase_margin == pytest.approx(dfm.phase_margin, abs=1.0)
    assert wrong.gain_margin < 0.55 * good.gain_margin
    assert good.max_pole < 1.0 and wrong.max_pole < 1.0  # both linear loops are stable


def test_offset_slope_near_zero_torque_lowers_the_gain_margin() -> None:
    """d(DFM)/d(tau) = 1 + A/w = 4.3 at zero torque: margin ~6.7 / 4.3, still stable."""
    c = make_law(_params(estimator=Estimator.DFM))
    r1, r4 = analyze(c), analyze(c, dfm_slope=1.0 + 1.0 / 0.3)
    assert r4.gain_margin == pytest.approx(r1.gain_margin / (1.0 + 1.0 / 0.3), rel=0.05)
    assert r4.gain_margin > 1.0


def _law_kick(c: LawCoeffs) -> float:
    """Largest command increment when the motor angle moves by one count, plant frozen."""
    q = motor_encoder_step(c.params.motor_counts_per_turn, c.params.model.gear_ratio)
    s = law_init(c, 0.0, 0.0, 0.0)
    u_prev, kick = 0.0, 0.0
    for k in range(1, 60):
        s, o = law_step(c, s, LawInputs(k * DT, q if k >= 3 else 0.0, 0.0, math.nan, 0.0))
        kick = max(kick, abs(o.tau_m - u_prev))
        u_prev = o.tau_m
    return kick


@pytest.mark.parametrize("vel_hz", [0.0, 100.0])
def test_count_kick_is_what_the_law_does(vel_hz: float) -> None:
    tau_v = 1.0 / (HZ * vel_hz) if vel_hz else 0.0
    c = make_law(_params(velocity_tau=tau_v, slew_rate=1e9))
    assert count_kick(c) == pytest.approx(_law_kick(c), rel=1e-6)


def test_unfiltered_kick_exceeds_the_slew_step_above_about_one_hz() -> None:
    """The oscillation's criterion: raw velocity, Kd/dt = 14: 3.6 Nm per count at 1 Hz (fine),
    17.9 Nm at 5 Hz (4.5 slew steps); the default 100 Hz matched filter allows 7.0 Hz."""
    raw = make_law(_params(velocity_tau=0.0))
    assert count_kick(make_law(_params(omega_q=HZ * 1.0))) == pytest.approx(3.58, abs=0.01)
    assert count_kick(raw) == pytest.approx(17.9, abs=0.1)
    assert kick_limited_omega_q(raw) / HZ == pytest.approx(1.12, abs=0.05)
    filt = make_law(_params(velocity_tau=1.0 / (HZ * 100.0)))
    assert count_kick(filt) < 0.2 * count_kick(raw)
    assert 5.0 < kick_limited_omega_q(filt) / HZ < 10.0


def test_slew_equivalent_gain() -> None:
    assert slew_equivalent_gain(0.0, 4.0) == 1.0
    assert slew_equivalent_gain(1.0, 4.0) == pytest.approx(1.0, abs=1e-4)
    assert slew_equivalent_gain(40.0, 4.0) == pytest.approx(math.sqrt(2 / math.pi) * 0.1, rel=0.01)


def test_closed_loop_poles_match_eigenvalues_for_a_simple_loop() -> None:
    """1 + k z^-1/(1 - p z^-1) = 0 -> z = p - k."""
    loop = (np.array([0.0, 0.3]), np.array([1.0, -0.9]))
    assert closed_loop_poles(loop) == pytest.approx(np.array([0.6]))
