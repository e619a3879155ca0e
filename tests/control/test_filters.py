"""Discretization coefficients vs scipy, difference-equation steps vs dlsim, differentiator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from sea_daemon.control.filters import (
    Discretization,
    FilterState,
    FirstOrderCoeffs,
    first_order_init,
    first_order_step,
    q_complement,
    q_filter,
    q_motor_inverse,
    velocity_coeffs,
    velocity_init,
    velocity_step,
)

DT = 1e-3
TAU = 1.0 / (2 * math.pi * 5.0)


def run(c: FirstOrderCoeffs, u: np.ndarray) -> np.ndarray:
    s = FilterState(0.0, 0.0)
    y = np.empty_like(u)
    for k, uk in enumerate(u):
        y[k], s = first_order_step(c, s, float(uk))
    return y


def test_tustin_q_hand_coefficients() -> None:
    c = q_filter(TAU, DT, Discretization.TUSTIN)
    assert c.b0 == pytest.approx(DT / (2 * TAU + DT))
    assert c.b1 == pytest.approx(DT / (2 * TAU + DT))
    assert c.a1 == pytest.approx((DT - 2 * TAU) / (2 * TAU + DT))


def test_zoh_q_hand_coefficients() -> None:
    c = q_filter(TAU, DT, Discretization.ZOH)
    e = math.exp(-DT / TAU)
    assert c.b0 == pytest.approx(0.0, abs=1e-15)
    assert c.b1 == pytest.approx(1 - e)
    assert c.a1 == pytest.approx(-e)


@pytest.mark.parametrize("method", list(Discretization))
def test_complement_is_one_minus_q(method: Discretization) -> None:
    q = q_filter(TAU, DT, method)
    h = q_complement(TAU, DT, method)
    assert h.a1 == pytest.approx(q.a1)
    assert h.b0 == pytest.approx(1.0 - q.b0)
    assert h.b1 == pytest.approx(q.a1 - q.b1)


@pytest.mark.parametrize(
    ("method", "scipy_method"),
    [(Discretization.TUSTIN, "bilinear"), (Discretization.ZOH, "zoh")],
)
@pytest.mark.parametrize("which", ["q", "one_minus_q", "q_js_b"])
def test_step_matches_dlsim_of_continuous_tf(method: Discretization, scipy_method: str, which: str) -> None:
    if which == "q":
        num, den, c = [1.0], [TAU, 1.0], q_filter(TAU, DT, method)
    elif which == "one_minus_q":
        num, den, c = [TAU, 0.0], [TAU, 1.0], q_complement(TAU, DT, method)
    else:
        num, den, c = [0.625, 1.023], [TAU, 1.0], q_motor_inverse(0.625, 1.023, TAU, DT, method)
    rng = np.random.default_rng(1)
    u = rng.normal(size=300)
    # independent path: continuous TF -> state space -> scipy discretization -> dlsim
    sysd = signal.cont2discrete(signal.tf2ss(num, den), DT, method=scipy_method)
    _, y_ref, _ = signal.dlsim(sysd, u)
    np.testing.assert_allclose(run(c, u), y_ref[:, 0], rtol=1e-9, atol=1e-9)


def test_init_is_steady_state() -> None:
    c = q_motor_inverse(0.625, 1.023, TAU, DT)
    s = first_order_init(c, 2.0)
    y, s2 = first_order_step(c, s, 2.0)
    assert y == pytest.approx(1.023 * 2.0)
    assert s2.y_prev == pytest.approx(y)


def test_velocity_backward_difference_uses_measured_interval() -> None:
    c = velocity_coeffs(DT)
    s = velocity_init(0.0, 0.0)
    w, s = velocity_step(c, s, 0.001, 0.002)
    assert w == pytest.approx(2.0)
    # skipped cycle: 2 ms elapsed, angle advanced twice as far -> same velocity
    w, s = velocity_step(c, s, 0.003, 0.006)
    assert w == pytest.approx(2.0)
    # clock glitch (non-increasing time) falls back to the nominal dt
    w, s = velocity_step(c, s, 0.003, 0.007)
    assert w == pytest.approx(1.0)
    # a long stall is clamped to dt_max = 4 dt
    w, _ = velocity_step(c, s, 1.0, 0.007 + 0.008)
    assert w == pytest.approx(2.0)


def test_velocity_lowpass_matches_dlsim() -> None:
    tau_v = 0.002
    c = velocity_coeffs(DT, tau_v)
    rng = np.random.default_rng(2)
    theta = np.cumsum(rng.normal(scale=1e-3, size=200))
    s = velocity_init(0.0, 0.0)
    out = []
    for k, th in enumerate(theta, start=1):
        w, s = velocity_step(c, s, k * DT, float(th))
        out.append(w)
    raw = np.diff(np.concatenate([[0.0], theta])) / DT
    sysd = signal.cont2discrete(([1.0], [tau_v, 1.0]), DT, method="bilinear")
    _, ref = signal.dlsim(sysd, raw)
    np.testing.assert_allclose(out, ref[:, 0], rtol=1e-9, atol=1e-9)
