"""The sampled-data force loop as the engine runs it, in z: margins, poles, noise and P_cl.

Built from the SAME discretized coefficients as :func:`sea_daemon.control.law.law_step`, so it
describes the code, not an idealization. Timing of the daemon (and of the lockstep simulator):
the command ``u[n]`` computed in cycle n is held by the drive over ``[t_n, t_n+1)`` (ZOH); the
sensors are sampled on the SYNC of cycle n, at ``t_n``, and the law sees those samples in cycle
``n + 1``. So the measurement used in cycle n is ``theta(t_n-1)`` (``measurement_delay = 1``)
and the command that produced its last interval is ``u[n-2]`` (``pairing_delay = 2``). Blocks::

    plant      theta_m = G(z) u         exact ZOH of 1/(J s^2 + B s + K_s) (fixed output)
    sensors    y = z^-measurement_delay theta
    DFM        g K_s y_s                 g = slope of the DFM's nonlinearity (1 + A/w near 0)
    velocity   omega = (1 - z^-1)/dt F y_m, F the optional low-pass (1 if off)
    mDOB       Q F z^-pairing_delay u - Q(Js+B) omega,   TFOB = mDOB + (1 - Q F) DFM
    PD + FF    u = ff r + Kp e + D,  D = d_gain (1 - z^-1)/(1 - d_pole z^-1) e,  e = r - tau_hat

Rational functions are pairs of coefficient arrays in ascending powers of ``z^-1``. The slew
limiter is not linear; :func:`slew_equivalent_gain` gives its random-input describing function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal, special

from sea_daemon.control.filters import FirstOrderCoeffs
from sea_daemon.control.law import Estimator, LawCoeffs
from sea_daemon.control.model import motor_encoder_step, spring_encoder_step

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Tf = tuple[Array, Array]

__all__ = [
    "LoopModel",
    "LoopReport",
    "analyze",
    "closed_loop_poles",
    "loop_model",
    "slew_equivalent_gain",
    "tf_freq",
    "tf_h2",
    "tf_poles",
]


def _tf(num: object, den: object) -> Tf:
    return np.atleast_1d(np.asarray(num, dtype=np.float64)), np.atleast_1d(np.asarray(den, dtype=np.float64))


def _mul(a: Tf, b: Tf) -> Tf:
    return np.convolve(a[0], b[0]), np.convolve(a[1], b[1])


def _padd(p: Array, q: Array) -> Array:
    n = max(p.size, q.size)
    return np.pad(p, (0, n - p.size)) + np.pad(q, (0, n - q.size))


def _add(a: Tf, b: Tf) -> Tf:
    return _padd(np.convolve(a[0], b[1]), np.convolve(b[0], a[1])), np.convolve(a[1], b[1])


def _scale(a: Tf, k: float) -> Tf:
    return a[0] * k, a[1]


def _delay(n: int) -> Tf:
    num = np.zeros(n + 1)
    num[n] = 1.0
    return num, np.ones(1)


def _first(c: FirstOrderCoeffs) -> Tf:
    return _tf([c.b0, c.b1], [1.0, c.a1])


def tf_freq(h: Tf, f_hz: Array | float, dt: float) -> CArray:
    """Frequency response of ``h`` at ``f_hz`` [Hz] for sample time ``dt`` [s]."""
    zi = np.exp(-2j * math.pi * np.asarray(f_hz, dtype=np.float64) * dt)
    return np.asarray(np.polyval(h[0][::-1], zi) / np.polyval(h[1][::-1], zi), dtype=np.complex128)


def tf_poles(h: Tf) -> CArray:
    """Poles in z (roots of the denominator written in descending powers of z)."""
    den = np.trim_zeros(h[1], "b")
    return np.asarray(np.roots(den), dtype=np.complex128)


def closed_loop_poles(loop: Tf) -> CArray:
    """Closed-loop poles: the zeros of ``1 + L`` (roots of ``den_L + num_L`` in z)."""
    char = np.trim_zeros(_padd(loop[1], loop[0]), "b")
    return np.asarray(np.roots(char), dtype=np.complex128)


def tf_h2(h: Tf, n: int = 1 << 16) -> float:
    """Variance gain for unit white noise, ``(1/pi) int_0^pi |H(e^jw)|^2 dw`` (a frequency-domain
    integral: long polynomial products are too ill-conditioned for an impulse response)."""
    w = np.linspace(0.0, math.pi, n + 1)
    zi = np.exp(-1j * w)
    mag2 = np.abs(np.polyval(h[0][::-1], zi) / np.polyval(h[1][::-1], zi)) ** 2
    return float(np.trapezoid(mag2, w) / math.pi)


@dataclass(frozen=True, slots=True)
class LoopModel:
    """Transfer functions of the sampled loop (all in ascending powers of z^-1).

    ``loop`` L: broken at the command (u -> -(C tau_hat)); ``ref_to_torque`` r -> tau_s (the
    sampled P_cl); ``motor_noise_to_cmd`` and ``spring_noise_to_cmd``: encoder angle error [rad]
    -> u [Nm]; ``plant`` u -> tau_s (ZOH, K_s theta); ``estimate`` u -> tau_hat;
    ``controller`` C(z) e -> u; ``direct`` the estimate's own u -> tau_hat path (Q F z^-pair);
    ``per_motor_angle`` measured motor angle [rad] -> tau_hat.
    """

    dt: float
    loop: Tf
    ref_to_torque: Tf
    motor_noise_to_cmd: Tf
    spring_noise_to_cmd: Tf
    plant: Tf
    estimate: Tf
    controller: Tf
    direct: Tf
    per_motor_angle: Tf


def _plant_zoh(J: float, B: float, K: float, dt: float) -> Tf:
    """theta(t_k)/u for a fixed output, ZOH, as a function of z^-1 (strictly proper)."""
    numd, dend, _ = signal.cont2discrete(([1.0], [J, B, K]), dt, method="zoh")
    num = np.atleast_1d(np.squeeze(np.asarray(numd, dtype=np.float64)))
    den = np.asarray(dend, dtype=np.float64)
    num = np.pad(num, (den.size - num.size, 0))  # same length: descending z == ascending z^-1
    return _tf(num, den)


def loop_model(
    c: LawCoeffs,
    *,
    estimator: Estimator | None = None,
    dfm_slope: float = 1.0,
    measurement_delay: int = 1,
    pairing_delay: int | None = None,
    slew_gain: float = 1.0,
) -> LoopModel:
    """The linearized sampled loop for law coefficients ``c`` (fixed output, true = nominal).

    ``estimator`` defaults to the configured one (DFM, MDOB or TFOB); ``dfm_slope`` g is
    d(DFM)/d(tau) of the measurement nonlinearity; ``pairing_delay`` defaults to what the law
    does (``1 + c.params.feedback_delay``); ``slew_gain`` N in (0, 1] replaces the slew limiter
    by its equivalent gain, ``u = u_prev + N (v - u_prev)``.
    """
    p = c.params
    dt = p.dt
    m = p.model
    est = Estimator(c.estimator if estimator is None else estimator)
    pair = 1 + p.feedback_delay if pairing_delay is None else pairing_delay
    g_theta = _plant_zoh(m.J_out, m.B_out, m.K_s, dt)
    meas = _delay(measurement_delay)
    y_theta = _mul(meas, g_theta)  # u -> measured angle (fixed output: theta_s = theta_m)
    vel: Tf = _tf(np.array([1.0, -1.0]) / dt, [1.0])
    if c.vel.lp is not None:
        vel = _mul(vel, _first(c.vel.lp))
    q = _first(c.obs.q)
    if c.vel.lp is not None:  # the law matches the velocity low-pass F on the other paths
        q = _mul(q, _first(c.vel.lp))
    one_minus_q = _add(_tf([1.0], [1.0]), _scale(q, -1.0))
    qm_vel = _mul(_first(c.obs.qm), vel)
    ks_g = dfm_slope * m.K_s
    zero: Tf = _tf([0.0], [1.0])
    # estimate = direct * u + (per_angle * y_theta): the angle path multiplied in once, so the
    # plant's poles appear once (no spurious cancelled copies)
    if est == Estimator.DFM:
        direct, est_m, est_s = zero, zero, _tf([ks_g], [1.0])
    elif est == Estimator.MDOB:
        direct, est_m, est_s = _mul(q, _delay(pair)), _scale(qm_vel, -1.0), zero
    elif est == Estimator.TFOB:
        direct, est_m, est_s = _mul(q, _delay(pair)), _scale(qm_vel, -1.0), _scale(one_minus_q, ks_g)
    else:
        raise ValueError(f"loop_model supports DFM, MDOB and TFOB, not {est.name}")
    per_angle = _add(est_m, est_s)
    est_u = _mul(per_angle, y_theta) if est == Estimator.DFM else _add(direct, _mul(per_angle, y_theta))
    pc = c.pd
    d_tf = _tf(np.array([1.0, -1.0]) * pc.d_gain, [1.0, -pc.d_pole])
    ctrl = _add(_tf([pc.kp], [1.0]), d_tf)  # C(z): e -> u (integral not modelled)
    if slew_gain != 1.0:
        lim: Tf = _tf([slew_gain], [1.0, -(1.0 - slew_gain)])
    else:
        lim = _tf([1.0], [1.0])
    loop = _mul(_mul(lim, ctrl), est_u)
    one_plus_l = _add(_tf([1.0], [1.0]), loop)
    closed = (one_plus_l[1], one_plus_l[0])  # 1 / (1 + L)
    r_to_u = _mul(_mul(lim, _add(_tf([pc.ff], [1.0]), ctrl)), closed)
    plant = _scale(g_theta, m.K_s)
    r_to_tau = _mul(r_to_u, plant)
    n_m = _mul(_mul(_mul(lim, ctrl), _scale(est_m, -1.0)), closed)
    n_s = _mul(_mul(_mul(lim, ctrl), _scale(est_s, -1.0)), closed)
    return LoopModel(dt, loop, r_to_tau, n_m, n_s, plant, est_u, ctrl, direct, est_m)


def slew_equivalent_gain(sigma_du: float, step: float) -> float:
    """Random-input describing function of a slew limiter: a Gaussian command increment of
    std ``sigma_du`` [Nm] clipped to ``+-step`` [Nm] passes small signals with gain
    ``erf(step / (sqrt 2 sigma))`` (Booton's equivalent gain of a saturation)."""
    if sigma_du <= 0.0:
        return 1.0
    return float(special.erf(step / (math.sqrt(2.0) * sigma_du)))


@dataclass(frozen=True, slots=True)
class LoopReport:
    """Stability and noise of one configuration (see :func:`analyze`).

    ``max_pole`` largest closed-loop pole modulus (< 1: stable); ``gain_margin`` [-] and
    ``phase_margin`` [deg] at the crossovers of L, with their frequencies [Hz]; ``cmd_noise``
    and ``du_noise`` [Nm]: std of the command and of its per-cycle increment caused by encoder
    quantization (white, q^2/12); ``slew_gain`` the limiter's equivalent gain for that ``du``
    noise; ``max_pole_slew`` the largest pole with the limiter replaced by it.
    """

    max_pole: float
    gain_margin: float
    gain_crossover_hz: float
    phase_margin: float
    phase_crossover_hz: float
    cmd_noise: float
    du_noise: float
    slew_gain: float
    max_pole_slew: float
    resonance_hz: float


def _margins(lm: LoopModel) -> tuple[float, float, float, float]:
    f = np.linspace(0.05, 0.5 / lm.dt - 0.05, 40000)
    L = tf_freq(lm.loop, f, lm.dt)
    mag = np.abs(L)
    ph = np.angle(L)
    gm, f_gm = math.inf, math.nan
    # phase crossover: -L crosses the negative real axis where Im L changes sign with Re L > 0 ...
    im = L.imag
    for i in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        if L.real[i] < 0.0 and mag[i] > 0.0 and 1.0 / mag[i] < gm:
            gm, f_gm = 1.0 / float(mag[i]), float(f[i])
    pm, f_pm = math.inf, math.nan
    for i in np.flatnonzero((mag[:-1] - 1.0) * (mag[1:] - 1.0) < 0.0):
        margin = 180.0 - abs(math.degrees(float(ph[i])))
        if margin < pm:
            pm, f_pm = margin, float(f[i])
    return gm, f_gm, pm, f_pm


def analyze(c: LawCoeffs, **kw: float | int | Estimator | None) -> LoopReport:
    """Margins, poles, command noise and the slew limiter's effect for law coefficients ``c``."""
    lm = loop_model(c, **kw)  # type: ignore[arg-type]
    p = c.params
    poles = closed_loop_poles(lm.loop)
    max_pole = float(np.max(np.abs(poles)))
    gm, f_gm, pm, f_pm = _margins(lm)
    var_m = motor_encoder_step(p.motor_counts_per_turn, p.model.gear_ratio) ** 2 / 12.0
    var_s = spring_encoder_step(p.spring_bits) ** 2 / 12.0
    diff = _tf([1.0, -1.0], [1.0])
    cmd_var = var_m * tf_h2(lm.motor_noise_to_cmd) + var_s * tf_h2(lm.spring_noise_to_cmd)
    du_var = var_m * tf_h2(_mul(diff, lm.motor_noise_to_cmd)) + var_s * tf_h2(
        _mul(diff, lm.spring_noise_to_cmd)
    )
    n_eq = slew_equivalent_gain(math.sqrt(du_var), c.slew_step)
    lm_s = loop_model(c, slew_gain=n_eq, **kw)  # type: ignore[arg-type]
    poles_s = closed_loop_poles(lm_s.loop)
    f = np.linspace(0.5, 200.0, 4000)
    res = float(f[int(np.argmax(np.abs(tf_freq(lm.ref_to_torque, f, p.dt))))])
    return LoopReport(
        max_pole=max_pole,
        gain_margin=gm,
        gain_crossover_hz=f_gm,
        phase_margin=pm,
        phase_crossover_hz=f_pm,
        cmd_noise=math.sqrt(cmd_var),
        du_noise=math.sqrt(du_var),
        slew_gain=n_eq,
        max_pole_slew=float(np.max(np.abs(poles_s))),
        resonance_hz=res,
    )


def count_kick(c: LawCoeffs, n: int = 64) -> float:
    """Largest per-cycle command increment [Nm] that ONE motor-encoder count causes through the
    estimator and C_f, before the plant reacts: ``max |(1 - z^-1) C (-est_m) q_m 1(k)|``.

    Above the slew step (``slew_rate dt``) the limiter clips the kick's fast return more than
    its rise, so every count leaves a net torque impulse in the direction the motor moved:
    negative damping (see docs/reproduce/REPORT.md, the TFOB-PD oscillation).
    """
    lm = loop_model(c)
    p = c.params
    q_m = motor_encoder_step(p.motor_counts_per_turn, p.model.gear_ratio)
    # frozen plant: u = -C (per_motor_angle theta + direct u)  =>  u/theta = -C a / (1 + C d)
    ca = _mul(lm.controller, lm.per_motor_angle)
    one_cd = _add(_tf([1.0], [1.0]), _mul(lm.controller, lm.direct))
    path = _mul(_scale(ca, -1.0), (one_cd[1], one_cd[0]))
    u = signal.lfilter(path[0], path[1], np.full(n, q_m))
    return float(np.max(np.abs(np.diff(np.concatenate([[0.0], u])))))


def kick_limited_omega_q(c: LawCoeffs, hi_hz: float = 200.0) -> float:
    """Largest omega_Q [rad/s] whose :func:`count_kick` stays below the slew step of ``c``
    (bisection; the kick grows with omega_Q). Above it the slew limiter rectifies the kicks."""
    import dataclasses

    def kick(w: float) -> float:
        return count_kick(_remake(c, dataclasses.replace(c.params, omega_q=w)))

    lo, hi = 2.0 * math.pi * 0.01, 2.0 * math.pi * hi_hz
    if kick(hi) < c.slew_step:
        return hi
    if kick(lo) >= c.slew_step:
        return lo
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if kick(mid) < c.slew_step else (lo, mid)
    return lo


def _remake(c: LawCoeffs, params: object) -> LawCoeffs:
    from sea_daemon.control.law import make_law

    return make_law(params, previous=c)  # type: ignore[arg-type]
