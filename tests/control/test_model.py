"""Tests of the plant model and the analytic closed-loop claims of docs/tfob-notes.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sea_daemon.control.model import (
    PAPER_KD,
    PAPER_KP,
    PAPER_MODEL,
    SeaModel,
    closed_loop,
    dfm_loop_discrete_poles,
    h_ratio,
    loop_gain,
    motor_encoder_step,
    motor_to_spring_torque,
    spring_deflection_tf,
    spring_encoder_step,
)


def dc_gain(tf: object) -> float:
    num = np.atleast_1d(tf.num)  # type: ignore[attr-defined]
    den = np.atleast_1d(tf.den)  # type: ignore[attr-defined]
    return float(num[-1] / den[-1])


def test_output_side_reflection() -> None:
    m = PAPER_MODEL
    assert m.J_out == pytest.approx(0.625)
    assert m.B_out == pytest.approx(1.023)
    assert m.to_output_angle(2.0 * math.pi) == pytest.approx(2.0 * math.pi / 100.0)
    assert m.to_output_torque(0.05) == pytest.approx(5.0)
    assert m.to_motor_torque(m.to_output_torque(0.123)) == pytest.approx(0.123)


def test_h_ratio_uses_configured_counts() -> None:
    assert h_ratio(2000, 100, 19) == pytest.approx(2.62144)
    assert h_ratio(8000, 100, 19) == pytest.approx(0.65536)
    assert motor_encoder_step(2000, 100) == pytest.approx(2 * math.pi / 200000)
    assert spring_encoder_step(19) == pytest.approx(2 * math.pi / 524288)


def test_invalid_model_rejected() -> None:
    with pytest.raises(ValueError):
        SeaModel(gear_ratio=0.0)
    with pytest.raises(ValueError):
        SeaModel(B_l=-1.0)


@pytest.mark.parametrize("kp", [1.0, 2.0, 4.0])
def test_closed_loop_dc_gain_without_and_with_feedforward(kp: float) -> None:
    no_ff = closed_loop(PAPER_MODEL, kp, PAPER_KD, feedforward=False)
    ff = closed_loop(PAPER_MODEL, kp, PAPER_KD, feedforward=True)
    assert dc_gain(no_ff) == pytest.approx(kp / (1.0 + kp))
    assert dc_gain(ff) == pytest.approx(1.0)


def test_paper_gain_dc_is_one_half() -> None:
    assert dc_gain(closed_loop(PAPER_MODEL, feedforward=False)) == pytest.approx(0.5)


def test_fixed_output_closed_loop_resonance() -> None:
    poles = np.roots(closed_loop(PAPER_MODEL, PAPER_KP, PAPER_KD).den)
    wn = float(np.abs(poles[0]))
    zeta = float(-poles[0].real / wn)
    assert wn / (2 * math.pi) == pytest.approx(20.0, abs=0.5)
    assert zeta == pytest.approx(0.45, abs=0.01)


def test_closed_loop_matches_frequency_response_of_parts() -> None:
    m = PAPER_MODEL
    w = np.array([0.3, 7.0, 120.0])
    s = 1j * w
    Pm = 1 / (m.J_out * s + m.B_out)
    Pl = 1 / (m.J_l * s + m.B_l)
    Ts = 1 / (s + m.K_s * Pl)
    C = PAPER_KP + PAPER_KD * s
    L = m.K_s * Pm * Ts
    expected = C * L / (1 + (1 + C) * L)
    _, h = closed_loop(m, feedforward=False, fixed_output=False).freqresp(w)
    np.testing.assert_allclose(h, expected, rtol=1e-9)
    _, hts = spring_deflection_tf(m, fixed_output=False).freqresp(w)
    np.testing.assert_allclose(hts, Ts, rtol=1e-9)
    _, hol = motor_to_spring_torque(m, fixed_output=False).freqresp(w)
    np.testing.assert_allclose(hol, L / (1 + L), rtol=1e-9)


def test_free_load_approaches_fixed_output_for_heavy_load() -> None:
    heavy = SeaModel(J_l=1e9)
    w = np.array([5.0, 50.0])
    nf, df = loop_gain(heavy, fixed_output=False)
    nx, dx = loop_gain(heavy, fixed_output=True)
    lf = np.polyval(nf, 1j * w) / np.polyval(df, 1j * w)
    lx = np.polyval(nx, 1j * w) / np.polyval(dx, 1j * w)
    np.testing.assert_allclose(lf, lx, rtol=1e-4)


@pytest.mark.parametrize("dt", [1e-3, 2e-4])
@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_loop_stable_output_side_unstable_raw_motor_side(dt: float, delay: int) -> None:
    ok = dfm_loop_discrete_poles(PAPER_MODEL, PAPER_KP, PAPER_KD, dt, delay_samples=delay)
    bad = dfm_loop_discrete_poles(
        PAPER_MODEL, PAPER_KP, PAPER_KD, dt, delay_samples=delay, use_motor_side_inertia=True
    )
    assert np.max(np.abs(ok)) < 0.999
    assert np.max(np.abs(bad)) > 1.5


def test_sampled_free_load_loop_marginal_rigid_body_only() -> None:
    p = dfm_loop_discrete_poles(PAPER_MODEL, PAPER_KP, PAPER_KD, 1e-3, fixed_output=False)
    assert np.max(np.abs(p)) < 1.0 + 1e-9
    # everything but the load's free rigid-body mode (and the controller memory) is damped
    assert np.sum(np.abs(p) > 0.9999) <= 2
