"""Steady-state Kalman estimator: design sanity, update equations, and that it beats TFOB."""

from __future__ import annotations

import math

import numpy as np
import pytest
from control_helpers import Recording
from test_estimators import offline_tfob

from sea_daemon.control.kalman import (
    KalmanState,
    kalman_design,
    kalman_init,
    kalman_noise_from_resolution,
    kalman_step,
)
from sea_daemon.control.model import PAPER_MODEL, motor_encoder_step

DT = 1e-3
NOISE = kalman_noise_from_resolution(PAPER_MODEL, 2000, 19)
KC = kalman_design(PAPER_MODEL, NOISE, DT)


def test_noise_from_quantization() -> None:
    q = motor_encoder_step(2000, 100)
    assert NOISE.motor_angle_var == pytest.approx(q * q / 12)
    q_s = 2 * math.pi / 2**19
    assert NOISE.dfm_var == pytest.approx((4950 * q_s) ** 2 / 12 + 0.02**2)


def test_estimator_error_dynamics_stable() -> None:
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 1.0]])
    err = (np.eye(4) - np.asarray(KC.K) @ C) @ np.asarray(KC.A)
    assert np.max(np.abs(np.linalg.eigvals(err))) < 1.0


def test_step_equals_matrix_form() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=4)
    u, th, d = rng.normal(size=3)
    s = kalman_step(KC, KalmanState(*map(float, x)), float(u), float(th), float(d))
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 1.0]])
    xp = np.asarray(KC.A) @ x + np.asarray(KC.Bu) * u
    xn = xp + np.asarray(KC.K) @ (np.array([th, d]) - C @ xp)
    np.testing.assert_allclose(np.array(s), xn, rtol=1e-12, atol=1e-12)


def test_constant_offset_is_identified() -> None:
    tau_s = 2.0
    s = kalman_init(0.0, tau_s + 1.0)
    for _ in range(5000):
        s = kalman_step(KC, s, tau_s, 0.0, tau_s + 1.0)
    assert s.tau_s == pytest.approx(tau_s, abs=1e-3)
    assert s.offset == pytest.approx(1.0, abs=1e-3)


def test_kalman_beats_best_tfob_with_direction_dependent_offset(
    bench_recording: Recording,
) -> None:
    """Measured on the simulated bench: Kalman RMSE vs the best TFOB over omega_Q 1-20 Hz."""
    best_tfob = math.inf
    for f in (1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 20.0):
        errs = []
        for run in bench_recording.runs:
            est = offline_tfob(run, 2 * math.pi * f)
            errs.append((est - run["tau_true"])[run["t"] >= 1.0])
        best_tfob = min(best_tfob, float(np.sqrt(np.mean(np.concatenate(errs) ** 2))))
    kalman = bench_recording.rmse("tau_kalman")
    print(f"best TFOB {best_tfob:.3f} Nm, Kalman {kalman:.3f} Nm")
    assert kalman < 0.75 * best_tfob
