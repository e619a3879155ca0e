"""Small pure closed-loop simulation of the fixed-output SEA, for tests only.

Plant: output-side motor inertia J, damping B, spring K_s to a fixed output (exact ZOH
discretization, motor torque held over each sample). Measurements: motor angle quantized by
the output-side motor-encoder step; spring deflection with a direction-dependent offset
(``offset_nm * tanh(tau_s / offset_width_nm) / K_s`` rad: flips with the sign of the true
spring torque over a narrow band, so a DFM-fed loop cannot chatter on it)
quantized by the spring-encoder step. The law under test closes the loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from sea_daemon.control.law import LawCoeffs, LawInputs, LawOutput, law_init, law_step
from sea_daemon.control.model import SeaModel, motor_encoder_step, spring_encoder_step


@dataclass
class SimResult:
    t: NDArray[np.float64]
    tau_true: NDArray[np.float64]
    tau_ref: NDArray[np.float64]
    tau_m: NDArray[np.float64]
    theta_m_meas: NDArray[np.float64]
    theta_s_meas: NDArray[np.float64]
    out: list[LawOutput]

    def est(self, name: str) -> NDArray[np.float64]:
        return np.array([getattr(o, name) for o in self.out])

    def rmse(self, name: str, skip: float = 0.0) -> float:
        m = self.t >= skip
        return float(np.sqrt(np.mean((self.est(name)[m] - self.tau_true[m]) ** 2)))


def plant_matrices(model: SeaModel, dt: float) -> tuple[list[float], list[float]]:
    J, B, K = model.J_out, model.B_out, model.K_s
    A = np.array([[0.0, 1.0], [-K / J, -B / J]])
    Bc = np.array([[0.0], [1.0 / J]])
    M = linalg.expm(np.block([[A, Bc], [np.zeros((1, 3))]]) * dt)
    return [float(M[0, 0]), float(M[0, 1]), float(M[1, 0]), float(M[1, 1])], [
        float(M[0, 2]),
        float(M[1, 2]),
    ]


def simulate(
    coeffs: LawCoeffs | Callable[[int], LawCoeffs],
    ref: Callable[[float], float],
    duration: float,
    *,
    model: SeaModel,
    dt: float,
    motor_cpt: float = 2000.0,
    spring_bits: int = 19,
    offset_nm: float = 1.0,
    offset_width_nm: float = 0.25,
    theta_s_step: Callable[[float], float] | None = None,
) -> SimResult:
    """Run the loop; ``coeffs`` may be a function of the cycle index (live reconfiguration)."""
    a, b = plant_matrices(model, dt)
    q_m = motor_encoder_step(motor_cpt, model.gear_ratio)
    q_s = spring_encoder_step(spring_bits)
    K = model.K_s
    n = round(duration / dt)
    get = coeffs if callable(coeffs) else (lambda _k: coeffs)
    th, w = 0.0, 0.0
    c0 = get(0)
    state = law_init(c0, 0.0, 0.0, 0.0)
    t_arr = np.empty(n)
    tau_true = np.empty(n)
    tau_ref = np.empty(n)
    tau_m = np.empty(n)
    th_m_arr = np.empty(n)
    th_s_arr = np.empty(n)
    outs: list[LawOutput] = []
    for k in range(n):
        t = k * dt
        ts = K * th
        th_s = (
            th + offset_nm * math.tanh(ts / offset_width_nm) / K + (theta_s_step(t) if theta_s_step else 0.0)
        )
        meas_m = round(th / q_m) * q_m
        meas_s = round(th_s / q_s) * q_s
        r = ref(t)
        state, out = law_step(get(k), state, LawInputs(t, meas_m, meas_s, ts, r))
        u = out.tau_m
        t_arr[k] = t
        tau_true[k] = ts
        tau_ref[k] = r
        tau_m[k] = u
        th_m_arr[k] = meas_m
        th_s_arr[k] = meas_s
        outs.append(out)
        th, w = a[0] * th + a[1] * w + b[0] * u, a[2] * th + a[3] * w + b[1] * u
    return SimResult(t_arr, tau_true, tau_ref, tau_m, th_m_arr, th_s_arr, outs)


def sine(amp: float, f_hz: float) -> Callable[[float], float]:
    return lambda t: amp * math.sin(2.0 * math.pi * f_hz * t)
