"""Steady-state Kalman estimator of the transmission (spring) torque, beyond the paper.

Model (output side of the gear, sample time dt, motor torque held over each sample)::

    state  x = [theta_m, omega_m, tau_s, d]      rad, rad/s, Nm, Nm
    theta_m' = omega_m
    omega_m' = (tau_m - tau_s - B omega_m + w_u) / J        w_u: motor torque error, PSD q_u
    tau_s'   = w_tau                                          spring torque random walk, PSD q_tau
    d'       = w_d                                            DFM offset random walk, PSD q_d
    y1 = theta_m + v1                  motor encoder,  var r_theta = q_m^2 / 12
    y2 = tau_dfm = tau_s + d + v2      DFM,            var r_dfm = (K_s q_s)^2 / 12 + sigma_cal^2

The load is not modelled: the spring torque is an unknown input seen by the motor, exactly
as in the mDOB, so the filter works for a fixed output and for a free load alike. ``d`` is the
slowly varying residual DFM error (direction-dependent offset, hysteresis, calibration drift):
it is only distinguishable from ``tau_s`` through the motor dynamics, which is what makes the
estimate robust to it. Continuous noise is discretized with Van Loan's method; the steady-state
gain comes from ``scipy.linalg.solve_discrete_are`` once. The per-sample update is
predict-then-correct in plain floats (a posteriori estimate returned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from sea_daemon.control.model import SeaModel, motor_encoder_step, spring_encoder_step
from sea_daemon.control.records import fast_new

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


__all__ = [
    "KalmanCoeffs",
    "KalmanNoise",
    "KalmanState",
    "kalman_design",
    "kalman_init",
    "kalman_noise_from_resolution",
    "kalman_step",
]


@dataclass(frozen=True, slots=True)
class KalmanNoise:
    """Noise intensities of the Kalman model (see module docstring).

    ``motor_torque_psd`` q_u [Nm^2 s], ``torque_rate_psd`` q_tau [Nm^2/s],
    ``offset_rate_psd`` q_d [Nm^2/s], ``motor_angle_var`` r_theta [rad^2],
    ``dfm_var`` r_dfm [Nm^2].
    """

    motor_torque_psd: float
    torque_rate_psd: float
    offset_rate_psd: float
    motor_angle_var: float
    dfm_var: float


def kalman_noise_from_resolution(
    model: SeaModel,
    motor_counts_per_turn: float,
    spring_bits: int,
    *,
    calibration_sd: float = 0.02,
    motor_torque_psd: float = 1e-5,
    torque_rate_psd: float = 1.0e3,
    offset_rate_psd: float = 1.0,
) -> KalmanNoise:
    """Noise from encoder quantization (step^2/12) plus calibration; process PSDs as given.

    ``calibration_sd`` [Nm] is the DFM's residual white error beyond quantization. The default
    process intensities suit references up to a few Hz and a DFM offset of about 1 Nm that flips
    with the force direction; tune them with ``tuning`` or a simulation sweep.
    """
    q_m = motor_encoder_step(motor_counts_per_turn, model.gear_ratio)
    q_s = spring_encoder_step(spring_bits)
    return KalmanNoise(
        motor_torque_psd=motor_torque_psd,
        torque_rate_psd=torque_rate_psd,
        offset_rate_psd=offset_rate_psd,
        motor_angle_var=q_m * q_m / 12.0,
        dfm_var=(model.K_s * q_s) ** 2 / 12.0 + calibration_sd**2,
    )


@dataclass(frozen=True, slots=True)
class KalmanCoeffs:
    """Discrete model and steady-state gain flattened into floats for the hot path.

    Prediction: ``theta += a01 omega + a02 tau + b0 u``; ``omega = a11 omega + a12 tau + b1 u``;
    ``tau``, ``d`` kept. Correction gains ``k{state}{measurement}`` (measurement 0 = theta_m,
    1 = DFM). ``A``, ``Bu``, ``K``, ``P`` (a priori covariance) are kept for analysis.
    """

    a01: float
    a02: float
    a11: float
    a12: float
    b0: float
    b1: float
    k00: float
    k01: float
    k10: float
    k11: float
    k20: float
    k21: float
    k30: float
    k31: float
    dt: float
    # the design's matrices, as plain nested tuples (picklable without numpy, for the loop
    # process); np.asarray(...) gives them back as arrays for analysis
    A: tuple[tuple[float, ...], ...]
    Bu: tuple[float, ...]
    K: tuple[tuple[float, ...], ...]
    P: tuple[tuple[float, ...], ...]


def kalman_design(model: SeaModel, noise: KalmanNoise, dt: float) -> KalmanCoeffs:
    """Discretize the model at ``dt`` [s] (ZOH, Van Loan) and solve the DARE once for the gain."""
    import numpy as np  # design and analysis only: the loop process never imports numpy
    from scipy import linalg  # design time only: the loop process never imports scipy

    J = model.J_out
    B = model.B_out
    Ac = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -B / J, -1.0 / J, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )
    Bc = np.array([[0.0], [1.0 / J], [0.0], [0.0]])
    Qc = np.diag([0.0, noise.motor_torque_psd / J**2, noise.torque_rate_psd, noise.offset_rate_psd])
    n = 4
    # ZOH for the input
    M = linalg.expm(np.block([[Ac, Bc], [np.zeros((1, n + 1))]]) * dt)
    Ad = M[:n, :n]
    Bd = M[:n, n:]
    # Van Loan for the process noise
    V = linalg.expm(np.block([[-Ac, Qc], [np.zeros((n, n)), Ac.T]]) * dt)
    Qd = Ad @ V[:n, n:]
    Qd = 0.5 * (Qd + Qd.T) + 1e-18 * np.eye(n)
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    R = np.diag([noise.motor_angle_var, noise.dfm_var])
    P = linalg.solve_discrete_are(Ad.T, C.T, Qd, R)
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    if not np.all(np.isfinite(K)):
        raise ValueError("Kalman design failed (non-finite gain); check the noise intensities")
    return KalmanCoeffs(
        a01=float(Ad[0, 1]),
        a02=float(Ad[0, 2]),
        a11=float(Ad[1, 1]),
        a12=float(Ad[1, 2]),
        b0=float(Bd[0, 0]),
        b1=float(Bd[1, 0]),
        k00=float(K[0, 0]),
        k01=float(K[0, 1]),
        k10=float(K[1, 0]),
        k11=float(K[1, 1]),
        k20=float(K[2, 0]),
        k21=float(K[2, 1]),
        k30=float(K[3, 0]),
        k31=float(K[3, 1]),
        dt=dt,
        A=_rows(Ad),
        Bu=tuple(float(v) for v in Bd[:, 0]),
        K=_rows(K),
        P=_rows(P),
    )


def _rows(m: NDArray[np.float64]) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


class KalmanState(NamedTuple):
    """A posteriori estimate: theta_m [rad], omega_m [rad/s], tau_s [Nm], DFM offset d [Nm]."""

    theta_m: float
    omega_m: float
    tau_s: float
    offset: float


def kalman_init(theta_m: float, tau_dfm: float, offset: float = 0.0) -> KalmanState:
    """Start at rest at ``theta_m`` [rad], spring torque = DFM - ``offset`` [Nm]."""
    if not math.isfinite(tau_dfm):
        tau_dfm = 0.0
    return KalmanState(theta_m, 0.0, tau_dfm - offset, offset)


def kalman_step(c: KalmanCoeffs, s: KalmanState, tau_m: float, theta_m: float, tau_dfm: float) -> KalmanState:
    """Predict with the torque ``tau_m`` [Nm] applied over the last interval, correct with the
    motor angle ``theta_m`` [rad] and ``tau_dfm`` [Nm] sampled now; ``.tau_s`` is the estimate.
    """
    w = s.omega_m
    tau = s.tau_s
    th_p = s.theta_m + c.a01 * w + c.a02 * tau + c.b0 * tau_m
    w_p = c.a11 * w + c.a12 * tau + c.b1 * tau_m
    d = s.offset
    i0 = theta_m - th_p
    i1 = tau_dfm - tau - d
    return fast_new(
        KalmanState,
        (
            th_p + c.k00 * i0 + c.k01 * i1,
            w_p + c.k10 * i0 + c.k11 * i1,
            tau + c.k20 * i0 + c.k21 * i1,
            d + c.k30 * i0 + c.k31 * i1,
        ),
    )
