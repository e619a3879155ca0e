"""Pure fits of the calibration routine: tare, spring, drive statics, motor model, noise.

No I/O, no clock: every function takes recorded arrays (one sample per control cycle, output side
unless a name ends in ``_motor``) and returns frozen results with a standard uncertainty (1 sigma)
per parameter. Uncertainties come from the least-squares covariance scaled by the residual
variance, inflated by ``n / n_eff`` where ``n_eff`` is the effective number of independent
samples from the residuals' autocorrelation (quantization residuals are strongly correlated, so
the plain formula would be several times too optimistic).

Models (fixed output, the load held by the bench torque sensor):

* spring: the spring encoder reads ``theta_s = x0 + tau/K_s + (A/K_s) tanh(tau/w) + (h/K_s) d``
  with ``tau`` the torque-sensor torque, ``A`` the direction-dependent offset that flips with the
  force over a band ``w`` (gear play crossed in the force direction), ``h`` a hysteresis that
  flips with the loading direction ``d`` (the sign of the reference's slope);
* drive statics: ``tau = g tau_cmd - F_c d + c`` over slow ramps (``g`` the drive's torque gain,
  ``F_c`` Coulomb friction, output side);
* motor model: ``J theta'' + B theta' + K_s theta = g tau_m`` with the command held over each
  period (exact zero-order hold), fitted output-error from the command to the torque sensor
  (``J = K_s / omega_n^2``, ``B = 2 zeta omega_n J``), initialised by an ARX fit; an
  equation-error fit on the low-passed encoder signals cross-checks it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize, signal

from sea_daemon.errors import FitError

Array = NDArray[np.float64]

__all__ = [
    "DriveStatics",
    "Estimate",
    "FitError",
    "MotorFit",
    "NoiseLevels",
    "SpringFit",
    "Tare",
    "dfm_table",
    "dfm_table_residual",
    "effective_samples",
    "fit_drive_statics",
    "fit_motor",
    "fit_motor_encoder",
    "fit_spring",
    "noise_levels",
    "observed_quantum",
    "simulate_motor",
    "spring_model",
    "tare",
]


@dataclass(frozen=True, slots=True)
class Estimate:
    """A fitted value with its standard uncertainty (1 sigma), both in `unit`."""

    value: float
    sigma: float
    unit: str = ""

    @property
    def rel(self) -> float:
        """Relative uncertainty ``sigma / |value|`` (inf for a zero value)."""
        return self.sigma / abs(self.value) if self.value != 0.0 else math.inf


def effective_samples(residual: Array, max_lag: int = 4000) -> float:
    """Effective number of independent samples ``n / (1 + 2 sum rho_k)`` of a residual series.

    The sum runs over the autocorrelation ``rho_k`` until it first drops below 0.05 (initial
    positive sequence); white residuals give ``n``, a slowly drifting quantization error far less.
    """
    r = np.asarray(residual, dtype=np.float64)
    r = r[np.isfinite(r)]
    n = r.size
    if n < 4:
        return float(max(n, 1))
    r = r - r.mean()
    var = float(np.dot(r, r))
    if var == 0.0:
        return float(n)
    lag = min(max_lag, n // 2)
    spec = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: lag + 1] / var
    below = np.flatnonzero(acf[1:] < 0.05)
    k = int(below[0]) if below.size else lag
    tau_int = 1.0 + 2.0 * float(np.sum(acf[1 : k + 1]))
    return float(min(n, max(1.0, n / max(tau_int, 1.0))))


def _covariance(jac: Array, residual: Array, n_params: int) -> Array:
    """Least-squares covariance ``s^2 (J^T J)^-1``, inflated for correlated residuals."""
    n = residual.size
    dof = max(n - n_params, 1)
    s2 = float(np.dot(residual, residual)) / dof
    inflate = n / effective_samples(residual)
    return np.asarray(linalg.pinv(jac.T @ jac) * s2 * inflate, dtype=np.float64)


# -- tare --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Tare:
    """Zero offsets at zero motor torque: torque sensor [N m], spring [rad], with their spread."""

    tsensor_offset: Estimate
    tsensor_std: float
    spring_offset: Estimate
    spring_std: float
    motor_std: float
    n: int


def tare(tau_sensor: Array, theta_s: Array, theta_m: Array) -> Tare:
    """Average the samples taken at rest with zero torque; the mean's sigma uses ``n_eff``."""
    ts = np.asarray(tau_sensor, dtype=np.float64)
    ok = np.isfinite(ts)
    if np.count_nonzero(ok) < 10:
        raise FitError("tare: fewer than 10 torque-sensor samples")
    ts, th_s, th_m = ts[ok], np.asarray(theta_s)[ok], np.asarray(theta_m)[ok]

    def mean_est(x: Array, unit: str) -> Estimate:
        sd = float(np.std(x))
        return Estimate(float(np.mean(x)), sd / math.sqrt(effective_samples(x)), unit)

    return Tare(
        tsensor_offset=mean_est(ts, "N m"),
        tsensor_std=float(np.std(ts)),
        spring_offset=mean_est(th_s, "rad"),
        spring_std=float(np.std(th_s)),
        motor_std=float(np.std(th_m - np.mean(th_m))),
        n=int(ts.size),
    )


# -- spring ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SpringFit:
    """Spring and transmission: stiffness, direction-dependent offset, hysteresis, fit quality.

    ``zero`` is the deflection reading at zero torque [rad] (the DFM offset is ``K_s zero``);
    residuals and ``nonlinearity`` (largest binned residual, fraction of the torque span) in N m.
    """

    K_s: Estimate
    offset: Estimate
    offset_width: Estimate
    hysteresis: Estimate
    zero: Estimate
    residual_rms: float
    linear_residual_rms: float
    nonlinearity: float
    torque_min: float
    torque_max: float
    n: int
    n_eff: float

    @property
    def dfm_offset(self) -> float:
        """The constant the DFM subtracts, ``K_s x0`` [N m]."""
        return self.K_s.value * self.zero.value


def spring_model(
    tau: Array,
    K_s: float,
    offset: float,
    width: float,
    zero: float = 0.0,
    hysteresis: float = 0.0,
    loading: Array | None = None,
) -> Array:
    """Deflection reading [rad] the spring model predicts for torque `tau` [N m] (module doc)."""
    t = np.asarray(tau, dtype=np.float64)
    x = zero + t / K_s
    if offset != 0.0 and width > 0.0:
        x = x + (offset / K_s) * np.tanh(t / width)
    if hysteresis != 0.0 and loading is not None:
        x = x + (hysteresis / K_s) * np.asarray(loading, dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


def _spring_basis(tau: Array, d: Array, width: float) -> Array:
    cols = [np.ones_like(tau), tau, d]
    if width > 0.0:
        cols.append(np.tanh(tau / width))
    return np.column_stack(cols)


def _binned_max(tau: Array, resid: Array, bins: int = 20) -> float:
    edges = np.linspace(float(tau.min()), float(tau.max()), bins + 1)
    idx = np.clip(np.digitize(tau, edges) - 1, 0, bins - 1)
    worst = 0.0
    for b in range(bins):
        sel = resid[idx == b]
        if sel.size >= 20:
            worst = max(worst, abs(float(sel.mean())))
    return worst


def fit_spring(theta_s: Array, tau: Array, loading: Array, *, min_span: float = 1.0) -> SpringFit:
    """Least-squares spring fit of the deflection reading against the (tared) sensor torque.

    `loading` is +1/-1 while the torque rises/falls, 0 while it holds; hold samples are left out:
    at a constant torque the sensor noise alone spreads the regressor, which flattens the fitted
    flip (errors in variables; 1 s of holds at zero widened it by 5 % on the simulator). The
    offset width is found by variable projection (every other parameter is linear for a fixed
    width), then all five are refined together for their covariance. An offset smaller than
    3 sigma is reported as 0.
    """
    x = np.asarray(theta_s, dtype=np.float64)
    t = np.asarray(tau, dtype=np.float64)
    d = np.asarray(loading, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(t) & np.isfinite(d) & (d != 0.0)
    x, t, d = x[ok], t[ok], d[ok]
    if x.size < 200:
        raise FitError(f"spring fit: only {x.size} valid samples")
    span = float(t.max() - t.min())
    if span < min_span or t.max() <= 0.0 or t.min() >= 0.0:
        raise FitError(
            f"spring fit: the torque sensor saw {t.min():+.2f} .. {t.max():+.2f} N m; the ramps must "
            f"cross zero and span at least {min_span} N m (is the output fixed to the sensor?)"
        )
    scale = float(np.std(x)) or 1.0

    def rss(width: float) -> float:
        basis = _spring_basis(t, d, width)
        coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
        r = (x - basis @ coef) / scale
        return float(np.dot(r, r))

    lin_basis = _spring_basis(t, d, 0.0)
    lin_coef, *_ = np.linalg.lstsq(lin_basis, x, rcond=None)
    lin_res = x - lin_basis @ lin_coef
    w_hi = 0.5 * max(abs(float(t.max())), abs(float(t.min())))
    grid = np.geomspace(0.01, w_hi, 60)
    costs = [rss(float(w)) for w in grid]
    i = int(np.argmin(costs))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    w0 = float(optimize.minimize_scalar(rss, bounds=(lo, hi), method="bounded").x)
    basis = _spring_basis(t, d, w0)
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)

    def resid(p: Array) -> Array:
        x0, c, hh, a, w = p
        return np.asarray((x0 + c * t + hh * d + a * np.tanh(t / w) - x) / scale, dtype=np.float64)

    sol = optimize.least_squares(resid, np.array([*coef, w0]), x_scale="jac")
    x0, c, hh, a, w = (float(v) for v in sol.x)
    r = sol.fun * scale
    cov = _covariance(sol.jac * scale, r, 5)
    K = 1.0 / c
    # delta method: K = 1/c, A = a/c, h = hh/c
    g_k = np.array([0.0, -K * K, 0.0, 0.0, 0.0])
    g_a = np.array([0.0, -a * K * K, 0.0, K, 0.0])
    g_h = np.array([0.0, -hh * K * K, K, 0.0, 0.0])

    def sd(g: Array) -> float:
        return math.sqrt(max(float(g @ cov @ g), 0.0))

    A = a * K
    sig_a, sig_w = sd(g_a), math.sqrt(max(cov[4, 4], 0.0))
    if abs(A) < 3.0 * sig_a or w <= 0.0:
        # no significant offset: the straight line with hysteresis is the model
        c_lin = float(lin_coef[1])
        K, A, w, sig_a, sig_w = 1.0 / c_lin, 0.0, 0.0, sig_a, 0.0
        x0, hh = float(lin_coef[0]), float(lin_coef[2])
        r = lin_res
        cov_l = _covariance(lin_basis, r, 3)
        g_k = np.array([0.0, -K * K, 0.0])
        g_h = np.array([0.0, -hh * K * K, K])
        cov = cov_l
        sig_x0 = math.sqrt(max(cov_l[0, 0], 0.0))
    else:
        sig_x0 = math.sqrt(max(cov[0, 0], 0.0))
    return SpringFit(
        K_s=Estimate(K, sd(g_k), "N m/rad"),
        offset=Estimate(A, sig_a, "N m"),
        offset_width=Estimate(abs(w), sig_w, "N m"),
        hysteresis=Estimate(hh * K, sd(g_h), "N m"),
        zero=Estimate(x0, sig_x0, "rad"),
        residual_rms=K * float(np.sqrt(np.mean(r**2))),
        linear_residual_rms=K * float(np.sqrt(np.mean(lin_res**2))),
        nonlinearity=K * _binned_max(t, r) / span,
        torque_min=float(t.min()),
        torque_max=float(t.max()),
        n=int(x.size),
        n_eff=effective_samples(r),
    )


def dfm_table(fit: SpringFit, points: int = 41) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """Lookup table for the DFM (``control.estimators.LookupTableCorrection``) from the fit.

    Breakpoints are the deflection readings at torques evenly spread over the calibrated range;
    the correction at each is ``tau - (K_s theta_s - K_s x0)``. None when there is no offset or
    the reading is not monotonic in torque (a table in theta_s could not represent it).
    """
    if fit.offset.value == 0.0 or fit.offset_width.value <= 0.0:
        return None
    taus = np.linspace(fit.torque_min, fit.torque_max, points)
    theta = spring_model(taus, fit.K_s.value, fit.offset.value, fit.offset_width.value, fit.zero.value)
    if np.any(np.diff(theta) <= 0.0):
        return None
    delta = taus - (fit.K_s.value * theta - fit.dfm_offset)
    return tuple(float(v) for v in theta), tuple(float(v) for v in delta)


def dfm_table_residual(
    table: tuple[tuple[float, ...], tuple[float, ...]], fit: SpringFit, theta_s: Array, tau: Array
) -> float:
    """RMS [N m] of the table-corrected DFM against the sensor torque on recorded data."""
    xs, ds = (np.asarray(v) for v in table)
    th = np.asarray(theta_s, dtype=np.float64)
    corrected = fit.K_s.value * th - fit.dfm_offset + np.interp(th, xs, ds)
    e = corrected - np.asarray(tau, dtype=np.float64)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2)))


# -- drive statics ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DriveStatics:
    """Slow-ramp balance of the motor: torque gain of the drive and Coulomb friction (output)."""

    gain: Estimate
    coulomb: Estimate
    bias: Estimate


def fit_drive_statics(tau_cmd: Array, tau: Array, loading: Array) -> DriveStatics:
    """Fit ``tau = g tau_cmd - F_c d + c`` on the ramp samples (``d`` = +-1, holds excluded)."""
    u = np.asarray(tau_cmd, dtype=np.float64)
    t = np.asarray(tau, dtype=np.float64)
    d = np.asarray(loading, dtype=np.float64)
    ok = np.isfinite(u) & np.isfinite(t) & (d != 0.0)
    if np.count_nonzero(ok) < 100 or np.all(d[ok] > 0) or np.all(d[ok] < 0):
        raise FitError("drive statics: need rising and falling ramps")
    basis = np.column_stack([u[ok], -d[ok], np.ones(np.count_nonzero(ok))])
    coef, *_ = np.linalg.lstsq(basis, t[ok], rcond=None)
    r = t[ok] - basis @ coef
    cov = _covariance(basis, r, 3)
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return DriveStatics(
        gain=Estimate(float(coef[0]), float(sig[0])),
        coulomb=Estimate(float(coef[1]), float(sig[1]), "N m"),
        bias=Estimate(float(coef[2]), float(sig[2]), "N m"),
    )


# -- motor model ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MotorFit:
    """Motor-side model from the excitation: J_m, B_m (motor side) and the fit's quality.

    ``vaf``: variance of the torque-sensor signal the model accounts for (1.0 = all), on the fit
    record and on the held-out validation record; residuals [N m]; ``delay`` in samples
    between the command row and the measurement row the model needs (1 in lockstep).
    """

    J_m: Estimate
    B_m: Estimate
    natural_frequency_hz: Estimate
    damping_ratio: Estimate
    gain: Estimate
    coulomb_motor: Estimate
    delay: int
    residual_rms: float
    vaf: float
    validation_rms: float
    validation_vaf: float
    n: int
    n_eff: float
    J_out: float
    B_out: float


def _zoh(wn: float, zeta: float, dt: float) -> tuple[Array, Array]:
    """Exact ZOH matrices of ``x'' + 2 zeta wn x' + wn^2 x = wn^2 u`` (closed form if underdamped)."""
    if zeta < 1.0:
        sig = zeta * wn
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        e, c, s = math.exp(-sig * dt), math.cos(wd * dt), math.sin(wd * dt)
        ad = e * np.array([[c + sig / wd * s, s / wd], [-(wn * wn) / wd * s, c - sig / wd * s]])
        bd = np.array([1.0 - ad[1, 1] - 2.0 * sig * ad[0, 1], wn * wn * ad[0, 1]])
        return ad, bd
    a = np.array([[0.0, 1.0], [-(wn**2), -2.0 * zeta * wn]])
    b = np.array([[0.0], [wn**2]])
    m = linalg.expm(np.block([[a, b], [np.zeros((1, 3))]]) * dt)
    return m[:2, :2], m[:2, 2]


def _basis(u: Array, wn: float, zeta: float, dt: float, delay: int) -> Array:
    """Columns: response to `u` (unit gain, from rest), free responses to x0 = e1 and e2."""
    ad, bd = _zoh(wn, zeta, dt)
    num, den = signal.ss2tf(ad, bd.reshape(2, 1), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    n = u.size
    forced = signal.lfilter(num[0], den, u)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    c = np.array([[1.0, 0.0]])
    free = []
    for i in (0, 1):
        # C Ad^j e_i is the impulse response of (Ad, Ad e_i, C, C e_i)
        e_i = np.eye(2)[:, i : i + 1]
        num_i, den_i = signal.ss2tf(ad, ad @ e_i, c, c @ e_i)
        free.append(signal.lfilter(num_i[0], den_i, impulse))
    cols = np.column_stack([forced, *free])
    if delay:
        cols = np.vstack([np.repeat(cols[:1], delay, axis=0), cols[: n - delay]])
    return np.asarray(cols, dtype=np.float64)


def simulate_motor(
    u: Array, dt: float, wn: float, zeta: float, gain: float, delay: int, x0: tuple[float, float] = (0, 0)
) -> Array:
    """Torque-sensor torque [N m] the fixed-output model predicts for command `u` [N m]."""
    cols = _basis(np.asarray(u, dtype=np.float64), wn, zeta, dt, delay)
    return np.asarray(cols @ np.array([gain, x0[0], x0[1]]), dtype=np.float64)


def _arx_guess(u: Array, y: Array, dt: float, delay: int) -> tuple[float, float] | None:
    k0 = delay + 3
    if y.size <= k0 + 10:
        return None
    rows = np.column_stack(
        [
            y[k0 - 1 : -1],
            y[k0 - 2 : -2],
            u[k0 - delay - 1 : u.size - delay - 1],
            u[k0 - delay - 2 : u.size - delay - 2],
        ]
    )
    ok = np.all(np.isfinite(rows), axis=1) & np.isfinite(y[k0:])
    if np.count_nonzero(ok) < 50:
        return None
    coef, *_ = np.linalg.lstsq(rows[ok], y[k0:][ok], rcond=None)
    poles = np.roots([1.0, -coef[0], -coef[1]])
    if np.any(np.abs(poles) >= 1.0) or np.all(np.abs(np.imag(poles)) < 1e-12):
        return None
    s = np.log(poles[0]) / dt
    wn = float(abs(s))
    zeta = float(-s.real / wn)
    if not (wn > 0.0 and 0.0 < zeta < 1.0):
        return None
    return wn, zeta


def _oe(
    u: Array, y: Array, fresh: NDArray[np.bool_], dt: float, delay: int, start: tuple[float, float]
) -> tuple[Array, Array, Array, float]:
    """Output-error fit of (log wn, log zeta) by variable projection; returns p, coef, jac, rss."""
    skip = delay + 2
    mask = fresh.copy()
    mask[:skip] = False
    yy = y[mask]

    def project(p: Array) -> tuple[Array, Array]:
        cols = _basis(u, math.exp(p[0]), math.exp(p[1]), dt, delay)[mask]
        coef, *_ = np.linalg.lstsq(cols, yy, rcond=None)
        return np.asarray(yy - cols @ coef, dtype=np.float64), np.asarray(coef, dtype=np.float64)

    sol = optimize.least_squares(
        lambda p: project(p)[0], np.log(np.array(start)), x_scale=np.array([0.01, 0.1]), method="lm"
    )
    r, coef = project(sol.x)
    return sol.x, coef, sol.jac, float(np.dot(r, r))


def fit_motor(
    u: Array,
    y: Array,
    dt: float,
    K_s: Estimate,
    gear_ratio: float,
    *,
    guess: tuple[float, float],
    fresh: Array | None = None,
    validation: tuple[Array, Array, Array | None] | None = None,
    coulomb: Estimate | None = None,
    max_delay: int = 3,
) -> MotorFit:
    """Output-error fit of the fixed-output motor model from command `u` to sensor torque `y`.

    `guess` is (natural frequency [rad/s], damping ratio) of the nominal model; an ARX fit refines
    it for each candidate delay 0..`max_delay` samples and the delay with the smallest residual
    wins. `fresh` masks samples whose sensor reading is fresh (stale ones are not compared).
    `coulomb` (output side, from :func:`fit_drive_statics`) is subtracted against the sign of
    the sensor-derived velocity; `validation` = (u, y, fresh) of a held-out record.
    """
    u = np.asarray(u, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y) if fresh is None else (np.asarray(fresh, dtype=bool) & np.isfinite(y))
    y = np.where(np.isfinite(y), y, 0.0)
    if np.count_nonzero(ok) < 1000:
        raise FitError(f"motor fit: only {np.count_nonzero(ok)} valid samples")
    f_c = coulomb.value if coulomb is not None and abs(coulomb.value) > 3.0 * coulomb.sigma else 0.0

    def effective(u_: Array, y_: Array) -> Array:
        if f_c == 0.0:
            return u_
        v = np.gradient(signal.savgol_filter(y_, 21, 2))
        return np.asarray(u_ - f_c * np.sign(v), dtype=np.float64)

    ue = effective(u, y)
    best: tuple[float, int, Array, Array, Array] | None = None
    for delay in range(max_delay + 1):
        start = _arx_guess(ue, y, dt, delay) or guess
        try:
            p, coef, jac, rss = _oe(ue, y, ok, dt, delay, start)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or rss < best[0]:
            best = (rss, delay, p, coef, jac)
    if best is None:
        raise FitError("motor fit: the output-error fit did not converge")
    _, delay, p, coef, jac = best
    wn, zeta = math.exp(p[0]), math.exp(p[1])
    cols = _basis(ue, wn, zeta, dt, delay)
    sel = ok.copy()
    sel[: delay + 2] = False
    r = y[sel] - cols[sel] @ coef
    cov = _covariance(jac, r, 2 + 3)
    cov_lin = _covariance(cols[sel], r, 3)
    sig_lwn, sig_lz = (math.sqrt(max(cov[i, i], 0.0)) for i in (0, 1))
    vaf = 1.0 - float(np.var(r)) / float(np.var(y[sel]))
    rel_k = K_s.rel
    J_out = K_s.value / wn**2
    B_out = 2.0 * zeta * wn * J_out
    rel_j = math.sqrt(rel_k**2 + (2.0 * sig_lwn) ** 2)
    rel_b = math.sqrt(rel_k**2 + sig_lwn**2 + sig_lz**2)
    n2 = gear_ratio**2
    val_rms, val_vaf = math.nan, math.nan
    if validation is not None:
        u2 = np.asarray(validation[0], dtype=np.float64)
        y2 = np.asarray(validation[1], dtype=np.float64)
        ok2 = (
            np.isfinite(y2) if validation[2] is None else (np.asarray(validation[2], bool) & np.isfinite(y2))
        )
        y2 = np.where(np.isfinite(y2), y2, 0.0)
        ok2[: delay + 2] = False
        cols = _basis(effective(u2, y2), wn, zeta, dt, delay)
        # the gain is the fitted one; only the initial state is free on held-out data
        x_coef, *_ = np.linalg.lstsq(cols[ok2][:, 1:], y2[ok2] - coef[0] * cols[ok2][:, 0], rcond=None)
        pred = coef[0] * cols[:, 0] + cols[:, 1:] @ x_coef
        r2 = y2[ok2] - pred[ok2]
        val_rms = float(np.sqrt(np.mean(r2**2)))
        val_vaf = 1.0 - float(np.var(r2)) / float(np.var(y2[ok2]))
    return MotorFit(
        J_m=Estimate(J_out / n2, rel_j * J_out / n2, "kg m^2"),
        B_m=Estimate(B_out / n2, rel_b * B_out / n2, "N m s/rad"),
        natural_frequency_hz=Estimate(wn / (2.0 * math.pi), sig_lwn * wn / (2.0 * math.pi), "Hz"),
        damping_ratio=Estimate(zeta, sig_lz * zeta),
        gain=Estimate(float(coef[0]), math.sqrt(max(cov_lin[0, 0], 0.0))),
        coulomb_motor=Estimate(
            f_c / gear_ratio, (coulomb.sigma if coulomb is not None else 0.0) / gear_ratio, "N m"
        ),
        delay=delay,
        residual_rms=float(np.sqrt(np.mean(r**2))),
        vaf=vaf,
        validation_rms=val_rms,
        validation_vaf=val_vaf,
        n=int(r.size),
        n_eff=effective_samples(r),
        J_out=J_out,
        B_out=B_out,
    )


def fit_motor_encoder(
    u: Array, tau: Array, theta_m: Array, dt: float, delay: int, cutoff_hz: float = 40.0
) -> tuple[float, float, float]:
    """Equation-error cross-check on the encoder: ``J theta'' + B theta' = tau_m - tau_s``.

    Every signal is low-passed by the same zero-phase filter at `cutoff_hz`, the held command is
    averaged over the two periods around each sample (zero-order hold), and (J, B) output side
    come from least squares. Returns (J [kg m^2], B [N m s/rad], residual RMS [N m]).
    """
    n = u.size - delay
    if n < 500:
        raise FitError("encoder cross-check: record too short")
    th = np.asarray(theta_m, dtype=np.float64)[delay:]
    ts = np.asarray(tau, dtype=np.float64)[delay:]
    uu = np.asarray(u, dtype=np.float64)[:n]
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(ts))):
        ts = np.interp(np.arange(n), np.flatnonzero(np.isfinite(ts)), ts[np.isfinite(ts)])
    b, a = signal.butter(2, 2.0 * cutoff_hz * dt)

    def lp(x: Array) -> Array:
        return np.asarray(signal.filtfilt(b, a, x), dtype=np.float64)

    u_mid = np.concatenate([[uu[0]], 0.5 * (uu[1:] + uu[:-1])])
    thf = lp(th)
    vel = np.gradient(thf, dt)
    acc = np.gradient(vel, dt)
    lhs = lp(u_mid) - lp(ts)
    edge = min(200, n // 10)
    sl = slice(edge, n - edge)
    basis = np.column_stack([acc[sl], vel[sl]])
    coef, *_ = np.linalg.lstsq(basis, lhs[sl], rcond=None)
    r = lhs[sl] - basis @ coef
    return float(coef[0]), float(coef[1]), float(np.sqrt(np.mean(r**2)))


# -- noise and quantization ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class NoiseLevels:
    """Observed quanta and at-rest noise of the three sensors; H from resolutions and measured.

    Angles output side [rad], torque [N m]. ``H`` = effective motor-angle error / effective
    spring-angle error, each ``sqrt(max(var_rest, q^2/12))`` with ``q`` the observed quantum;
    ``H_resolution`` = the configured quanta's ratio (the paper's definition).
    """

    motor_quantum: float
    spring_quantum: float
    tsensor_quantum: float
    motor_quantum_config: float
    spring_quantum_config: float
    motor_rest_std: float
    spring_rest_std: float
    tsensor_rest_std: float
    motor_error_std: float
    spring_error_std: float
    spring_noise_beyond_quantization: float
    H: float
    H_resolution: float


def observed_quantum(x: Array) -> float:
    """Smallest nonzero step between consecutive samples of a quantized signal (nan if none)."""
    v = np.asarray(x, dtype=np.float64)
    v = v[np.isfinite(v)]
    steps = np.abs(np.diff(v))
    scale = float(np.max(np.abs(v))) if v.size else 0.0
    steps = steps[steps > 1e-9 * max(scale, 1e-30)]
    return float(np.min(steps)) if steps.size else math.nan


def noise_levels(
    rest: tuple[Array, Array, Array],
    moving: tuple[Array, Array, Array],
    motor_quantum_config: float,
    spring_quantum_config: float,
) -> NoiseLevels:
    """Quanta from the moving record, noise from the rest record (theta_m, theta_s, tau_sensor)."""
    qm = observed_quantum(moving[0])
    qs = observed_quantum(moving[1])
    qt = observed_quantum(moving[2])
    qm = qm if math.isfinite(qm) else motor_quantum_config
    qs = qs if math.isfinite(qs) else spring_quantum_config
    sm, ss, st = (float(np.nanstd(np.asarray(x, dtype=np.float64))) for x in rest)
    em = math.sqrt(max(sm**2, qm**2 / 12.0))
    es = math.sqrt(max(ss**2, qs**2 / 12.0))
    extra = math.sqrt(max(ss**2 - qs**2 / 12.0, 0.0))
    return NoiseLevels(
        motor_quantum=qm,
        spring_quantum=qs,
        tsensor_quantum=qt,
        motor_quantum_config=motor_quantum_config,
        spring_quantum_config=spring_quantum_config,
        motor_rest_std=sm,
        spring_rest_std=ss,
        tsensor_rest_std=st,
        motor_error_std=em,
        spring_error_std=es,
        spring_noise_beyond_quantization=extra,
        H=em / es,
        H_resolution=motor_quantum_config / spring_quantum_config,
    )
