"""Choosing omega_Q: the paper's infinity-norm curves, and a recommender that works.

(a) :func:`paper_condition_curves` evaluates both sides of the paper's eq. (opt) and of its
simplified form (condition_simple) on a frequency grid (up to the Nyquist frequency of the loop
if ``dt`` is given). Read literally these have no interior optimum (docs/tfob-notes.md, pitfall 4): the
TFOB side is smallest at the lowest omega_Q and never below the DFM side, and the simplified
first term equals K_s for every omega_Q. They are provided to reproduce and plot the paper.

(b) :func:`recommend_omega_q` predicts the TFOB force-ESTIMATION error variance from the model,
using the same discretized filters as the running estimator, as the sum of three independent
parts, and returns its argmin:

* spring encoder: white quantization ``(K_s q_s)^2/12`` (+ extra white noise) through ``1 - Q``;
* motor encoder: white quantization ``q_m^2/12`` of the output-side angle through the
  differentiator (and its low-pass) and ``Q (J s + B)``: grows with omega_Q and with the rate;
* DFM offset: an offset of amplitude A that flips with the force direction is a square wave
  at the reference frequency (odd harmonics ``4A/(pi n)``), or ``A tanh(tau/width)`` for a
  flip spread over a force band, passed through ``1 - Q``; averaged over the given reference
  sines (equal time at each). The loop's own reaction to the offset is neglected.

The white-noise model of encoder quantization is pessimistic when the motor moves slowly
(quantization error is then correlated, not white): on the simulated paper bench the
prediction is 1.4 to 2.3 times the simulated RMSE (worst at high omega_Q, where the motor
encoder dominates) and its optimum is slightly lower (4 vs 5 Hz).

Variances of white noise through a filter are ``sigma^2 sum h[k]^2`` (impulse response).
With A = 0 there is nothing for the TFOB to win and the lowest omega_Q is returned (pitfall 5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from sea_daemon.control.filters import (
    Discretization,
    FirstOrderCoeffs,
    q_complement,
    q_filter,
    q_motor_inverse,
)
from sea_daemon.control.model import (
    PAPER_KD,
    PAPER_KP,
    SeaModel,
    loop_gain,
    motor_encoder_step,
    pd_tf,
    spring_encoder_step,
)

Array = NDArray[np.float64]

__all__ = [
    "PaperCurves",
    "Recommendation",
    "RmseParts",
    "frequency_grid",
    "paper_condition_curves",
    "predict_tfob_rmse",
    "recommend_omega_q",
]


def frequency_grid(dt: float | None = None, *, w_min: float = 1e-2, n: int = 2000) -> Array:
    """Log-spaced angular frequencies [rad/s] from ``w_min`` to Nyquist ``pi/dt`` (or 1e4)."""
    w_max = math.pi / dt if dt is not None else 1e4
    return np.logspace(math.log10(w_min), math.log10(w_max), n)


@dataclass(frozen=True, slots=True)
class PaperCurves:
    """Infinity norms (max over the grid) vs ``omega_q`` [rad/s]; units of tau_s per xi_s [Nm/rad].

    ``tfob`` = ``tfob_spring + tfob_motor`` (left of eq. opt), ``dfm`` (right of eq. opt),
    ``simple_tfob`` = ``simple_spring + simple_motor`` = ``||(1-Q) K_s|| + ||s Q H P_m^-1||``,
    ``simple_dfm`` = ``K_s``.
    """

    omega_q: Array
    tfob_spring: Array
    tfob_motor: Array
    tfob: Array
    dfm: Array
    simple_spring: Array
    simple_motor: Array
    simple_tfob: Array
    simple_dfm: Array
    H: float
    w: Array


def paper_condition_curves(
    model: SeaModel,
    omega_q: Sequence[float] | Array,
    *,
    H: float,
    kp: float = PAPER_KP,
    kd: float = PAPER_KD,
    dt: float | None = None,
    w: Array | None = None,
    fixed_output: bool = True,
) -> PaperCurves:
    """Evaluate the paper's eq. (opt) and (condition_simple) for each omega_Q [rad/s].

    ``H`` is the motor/spring error ratio (:func:`sea_daemon.control.model.h_ratio`); ``w`` the
    frequency grid [rad/s] (default :func:`frequency_grid` up to the Nyquist of ``dt``).
    """
    wg = frequency_grid(dt) if w is None else np.asarray(w, dtype=np.float64)
    s = 1j * wg
    nl, dl = loop_gain(model, fixed_output=fixed_output)
    L = np.polyval(nl, s) / np.polyval(dl, s)
    nc, dc = pd_tf(kp, kd)
    C = np.polyval(nc, s) / np.polyval(dc, s)
    D = 1.0 + L * (1.0 + C)
    Ks = model.K_s
    Ts = L / (Ks / (model.J_out * s + model.B_out))  # T_s = L / (K_s P_m)
    Pm_inv = model.J_out * s + model.B_out
    dfm_tf = np.abs(C * Ks * L / D)
    oq = np.asarray(omega_q, dtype=np.float64)
    t1 = np.empty_like(oq)
    t2 = np.empty_like(oq)
    s1 = np.empty_like(oq)
    s2 = np.empty_like(oq)
    for i, wq in enumerate(oq):
        Q = 1.0 / (s / wq + 1.0)
        t1[i] = np.max(np.abs(C * (1.0 - Q) * Ks * L / D))
        t2[i] = np.max(np.abs(s * H * C * Q * Ks * Ts / D))
        s1[i] = np.max(np.abs((1.0 - Q) * Ks))
        s2[i] = np.max(np.abs(s * Q * H * Pm_inv))
    dfm_norm = float(np.max(dfm_tf))
    return PaperCurves(
        omega_q=oq,
        tfob_spring=t1,
        tfob_motor=t2,
        tfob=t1 + t2,
        dfm=np.full_like(oq, dfm_norm),
        simple_spring=s1,
        simple_motor=s2,
        simple_tfob=s1 + s2,
        simple_dfm=np.full_like(oq, Ks),
        H=H,
        w=wg,
    )


@dataclass(frozen=True, slots=True)
class RmseParts:
    """Predicted TFOB estimation error [Nm]: total RMSE and each part's RMS contribution."""

    total: float
    offset: float
    spring_noise: float
    motor_noise: float


def _h2sq(num: Array, den: Array, n: int) -> float:
    imp = np.zeros(n)
    imp[0] = 1.0
    h = signal.lfilter(num, den, imp)
    return float(np.dot(h, h))


def _coeffs_nd(c: FirstOrderCoeffs) -> tuple[Array, Array]:
    return np.array([c.b0, c.b1]), np.array([1.0, c.a1])


def predict_tfob_rmse(
    model: SeaModel,
    omega_q: float,
    *,
    dt: float,
    motor_counts_per_turn: float,
    spring_bits: int,
    offset_nm: float,
    ref_freqs_hz: Sequence[float],
    ref_amps_nm: Sequence[float] = (4.0,),
    offset_width_nm: float = 0.0,
    spring_noise_sd: float = 0.0,
    velocity_tau: float = 0.0,
    method: Discretization = Discretization.TUSTIN,
) -> RmseParts:
    """Predicted TFOB estimation RMSE [Nm] at ``omega_q`` [rad/s] (see module docstring).

    ``motor_counts_per_turn`` at the motor shaft (what the decoder delivers), ``offset_nm`` [Nm]
    the direction-dependent DFM offset amplitude, flipping with the force sign over a band of
    ``offset_width_nm`` [Nm] (``A tanh(tau/width)``; 0 = abrupt, the worst case), reference sines
    at every ``ref_freqs_hz`` [Hz] x ``ref_amps_nm`` [Nm] (equal time each),
    ``spring_noise_sd`` [Nm] extra white DFM noise, ``velocity_tau`` [s] velocity low-pass.
    """
    tau_q = 1.0 / omega_q
    n = int(min(max(40.0 * tau_q / dt, 2000.0), 2_000_000.0))
    # spring noise through 1 - Q (1 - Q F with the law's matched velocity low-pass F)
    hp_n, hp_d = _coeffs_nd(q_complement(tau_q, dt, method))
    if velocity_tau > 0.0:
        qn, qd = _coeffs_nd(q_filter(tau_q, dt, method))
        fn, fd = _coeffs_nd(q_filter(velocity_tau, dt, method))
        qf_n = np.asarray(np.polymul(qn, fn), dtype=np.float64)
        hp_d = np.asarray(np.polymul(qd, fd), dtype=np.float64)
        hp_n = hp_d - qf_n
    var_s = (model.K_s * spring_encoder_step(spring_bits)) ** 2 / 12.0 + spring_noise_sd**2
    spring = var_s * _h2sq(hp_n, hp_d, n)
    # motor-angle noise through the differentiator (+ low-pass) and Q (J s + B)
    qm_n, qm_d = _coeffs_nd(q_motor_inverse(model.J_out, model.B_out, tau_q, dt, method))
    num: Array = np.asarray(np.polymul(qm_n, np.array([1.0, -1.0]) / dt), dtype=np.float64)
    den = qm_d
    if velocity_tau > 0.0:
        lp_n, lp_d = _coeffs_nd(q_filter(velocity_tau, dt, method))
        num = np.asarray(np.polymul(num, lp_n), dtype=np.float64)
        den = np.asarray(np.polymul(den, lp_d), dtype=np.float64)
    var_m = motor_encoder_step(motor_counts_per_turn, model.gear_ratio) ** 2 / 12.0
    motor = var_m * _h2sq(num, den, n)
    # direction-dependent offset: its harmonics through 1 - Q (discrete frequency response)
    offset = 0.0
    if offset_nm != 0.0 and len(ref_freqs_hz) > 0:
        acc = 0.0
        cases = [(f, a) for f in ref_freqs_hz for a in ref_amps_nm]
        for f, a in cases:
            n_max = max(1, int(0.5 / (f * dt)))
            if offset_width_nm <= 0.0:  # abrupt flip: square wave, odd harmonics 4A/(pi n)
                harm = np.arange(1, n_max + 1, 2, dtype=np.float64)
                amp = 4.0 * offset_nm / (math.pi * harm)
            else:  # A tanh(a sin(wt) / width), harmonics by FFT over one period
                n_fft = 8192
                ph = 2.0 * math.pi * np.arange(n_fft) / n_fft
                wave = offset_nm * np.tanh(a * np.sin(ph) / offset_width_nm)
                spec = np.fft.rfft(wave) * (2.0 / n_fft)
                k = min(n_max, spec.size - 1)
                harm = np.arange(1, k + 1, dtype=np.float64)
                amp = np.abs(spec[1 : k + 1])
            _, resp = signal.freqz(hp_n, hp_d, worN=2.0 * math.pi * f * dt * harm)
            acc += float(np.sum(0.5 * amp**2 * np.abs(resp) ** 2))
        offset = acc / len(cases)
    total = spring + motor + offset
    return RmseParts(math.sqrt(total), math.sqrt(offset), math.sqrt(spring), math.sqrt(motor))


@dataclass(frozen=True, slots=True)
class Recommendation:
    """Result of :func:`recommend_omega_q`: best omega_Q [rad/s] and the curves [Nm] vs grid."""

    omega_q: float
    omega_q_grid: Array
    rmse: Array
    offset: Array
    spring_noise: Array
    motor_noise: Array
    dfm_rmse: float

    @property
    def omega_q_hz(self) -> float:
        """Best omega_Q in Hz."""
        return self.omega_q / (2.0 * math.pi)

    @property
    def interior(self) -> bool:
        """True if the optimum is not at an end of the grid (a real trade-off was found)."""
        i = int(np.argmin(self.rmse))
        return 0 < i < len(self.rmse) - 1


def recommend_omega_q(
    model: SeaModel,
    *,
    dt: float,
    motor_counts_per_turn: float,
    spring_bits: int,
    offset_nm: float,
    ref_freqs_hz: Sequence[float] = (0.2, 0.5, 1.0),
    ref_amps_nm: Sequence[float] = (2.0, 4.0, 6.0),
    offset_width_nm: float = 0.0,
    spring_noise_sd: float = 0.0,
    velocity_tau: float = 0.0,
    method: Discretization = Discretization.TUSTIN,
    omega_q_grid: Sequence[float] | Array | None = None,
) -> Recommendation:
    """Sweep omega_Q (default 0.05 to 50 Hz, log) and return the predicted-RMSE argmin.

    ``dfm_rmse`` [Nm] is the prediction for the plain DFM (offset square wave + spring noise),
    for comparison. Arguments as in :func:`predict_tfob_rmse`.
    """
    grid = (
        2.0 * math.pi * np.logspace(math.log10(0.05), math.log10(50.0), 61)
        if omega_q_grid is None
        else np.asarray(omega_q_grid, dtype=np.float64)
    )
    parts = [
        predict_tfob_rmse(
            model,
            float(wq),
            dt=dt,
            motor_counts_per_turn=motor_counts_per_turn,
            spring_bits=spring_bits,
            offset_nm=offset_nm,
            ref_freqs_hz=ref_freqs_hz,
            ref_amps_nm=ref_amps_nm,
            offset_width_nm=offset_width_nm,
            spring_noise_sd=spring_noise_sd,
            velocity_tau=velocity_tau,
            method=method,
        )
        for wq in grid
    ]
    rmse = np.array([p.total for p in parts])
    var_s = (model.K_s * spring_encoder_step(spring_bits)) ** 2 / 12.0 + spring_noise_sd**2
    return Recommendation(
        omega_q=float(grid[int(np.argmin(rmse))]),
        omega_q_grid=grid,
        rmse=rmse,
        offset=np.array([p.offset for p in parts]),
        spring_noise=np.array([p.spring_noise for p in parts]),
        motor_noise=np.array([p.motor_noise for p in parts]),
        dfm_rmse=math.sqrt(offset_nm**2 + var_s),
    )
