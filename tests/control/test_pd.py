"""PD(+FF, +I) force controller: hand sequences, derivative filter vs scipy, anti-windup."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sea_daemon.control.pd import PdParams, pd_coeffs, pd_init, pd_step

DT = 1e-3


def test_pd_with_feedforward_hand_values() -> None:
    c = pd_coeffs(PdParams(kp=1.0, kd=0.014), DT)
    s = pd_init(c, 0.0, 0.0)
    # e = 2 - 0.5 = 1.5: u = 2 (ff) + 1.5 (P) + 0.014 * 1.5 / 1e-3 (D) = 24.5 -> saturated at 20
    s, u, sat = pd_step(c, s, 2.0, 0.5)
    assert (u, sat) == (20.0, True)
    # e unchanged: no derivative, u = 2 + 1.5
    s, u, sat = pd_step(c, s, 2.0, 0.5)
    assert (u, sat) == (pytest.approx(3.5), False)


def test_pd_without_feedforward() -> None:
    c = pd_coeffs(PdParams(kp=2.0, kd=0.0, feedforward=False), DT)
    _, u, _ = pd_step(c, pd_init(c), 3.0, 1.0)
    assert u == pytest.approx(4.0)


def test_derivative_on_measurement_has_no_reference_kick() -> None:
    c = pd_coeffs(PdParams(kp=0.0, kd=0.014, derivative_on_measurement=True), DT)
    s = pd_init(c, 0.0, 0.0)
    _, u, _ = pd_step(c, s, 5.0, 0.0)
    assert u == pytest.approx(5.0)  # only the feed-forward


def test_filtered_derivative_matches_backward_diff_discretization() -> None:
    kd, tau_d = 0.014, 0.003
    c = pd_coeffs(PdParams(kp=0.0, kd=kd, tau_d=tau_d, feedforward=False, tau_max=1e9), DT)
    rng = np.random.default_rng(5)
    e = rng.normal(size=200)
    s = pd_init(c)
    got = []
    for ek in e:
        s, u, _ = pd_step(c, s, float(ek), 0.0)
        got.append(u)
    sysd = signal.cont2discrete(([kd, 0.0], [tau_d, 1.0]), DT, method="backward_diff")
    _, ref = signal.dlsim(sysd, e)
    np.testing.assert_allclose(got, ref[:, 0], rtol=1e-9, atol=1e-9)


def test_integral_clamps_while_saturated_and_at_limit() -> None:
    c = pd_coeffs(PdParams(kp=0.0, kd=0.0, ki=100.0, i_limit=0.5, tau_max=1.0), DT)
    s = pd_init(c)
    for _ in range(100):
        s, _, _ = pd_step(c, s, 0.0, -1.0)  # e = +1 -> I grows 0.1 per step
    assert s.i_prev == pytest.approx(0.5)  # clamped at i_limit
    c2 = pd_coeffs(PdParams(kp=0.0, kd=0.0, ki=100.0, i_limit=50.0, tau_max=1.0), DT)
    s = pd_init(c2)
    for _ in range(100):
        s, u, sat = pd_step(c2, s, 0.95, -1.0)  # ff 0.95 + I -> saturates at 1.0
    assert sat and u == 1.0
    assert s.i_prev == pytest.approx(0.195)  # one step, then frozen while saturated
    # error reverses: integral unwinds immediately
    s2, _, _ = pd_step(c2, s, 0.0, 1.0)
    assert s2.i_prev < s.i_prev
    s3, _, _ = pd_step(c2, s, 0.0, -1.0, freeze_integral=True)
    assert s3.i_prev == s.i_prev


def test_invalid_params_rejected() -> None:
    with pytest.raises(ValueError):
        PdParams(kp=-1.0)
    with pytest.raises(ValueError):
        PdParams(tau_max=0.0)
