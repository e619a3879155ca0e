"""First-order discrete filters (Q, 1 - Q, Q (J s + B)) and the motor-velocity differentiator.

Coefficients are computed ONCE per (time constant, dt, method) with
``scipy.signal.cont2discrete``; the per-sample step is plain-float arithmetic.

A first-order section is the difference equation ``y[k] = b0 u[k] + b1 u[k-1] - a1 y[k-1]`` and
its state is the pair ``(u[k-1], y[k-1])``. Keeping past input and output (rather than a
transposed-form internal state) makes a coefficient change mid-run continuous: the new
difference equation simply continues from the old filter's last input and output.

Velocity: ``omega[k] = (theta[k] - theta[k-1]) / dt_k`` (backward difference over the measured
sample interval ``dt_k``, i.e. the mean velocity over the last interval, half a sample late),
optionally followed by a first-order low-pass ``1/(tau_v s + 1)`` (Tustin). Quantization of
theta by a step q gives white-ish velocity noise of variance ``2 q^2 / (12 dt^2)`` before the
low-pass: the noise that limits omega_Q (docs/tfob-notes.md, pitfall 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, NamedTuple

from sea_daemon.control.records import fast_new

if TYPE_CHECKING:
    pass


__all__ = [
    "Discretization",
    "FilterState",
    "FirstOrderCoeffs",
    "VelocityCoeffs",
    "VelocityState",
    "discretize_first_order",
    "first_order_init",
    "first_order_step",
    "hz_to_rad_s",
    "q_complement",
    "q_filter",
    "q_motor_inverse",
    "velocity_coeffs",
    "velocity_init",
    "velocity_step",
]


class Discretization(StrEnum):
    """How a continuous first-order filter is turned into a difference equation."""

    TUSTIN = "tustin"
    ZOH = "zoh"


_SCIPY_METHOD = {Discretization.TUSTIN: "bilinear", Discretization.ZOH: "zoh"}


def hz_to_rad_s(f_hz: float) -> float:
    """Convert a frequency in Hz to rad/s (``omega_Q`` is specified in rad/s in this package)."""
    return 2.0 * math.pi * f_hz


@dataclass(frozen=True, slots=True)
class FirstOrderCoeffs:
    """Coefficients of ``y[k] = b0 u[k] + b1 u[k-1] - a1 y[k-1]`` (units of y per unit of u)."""

    b0: float
    b1: float
    a1: float

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``(b0 + b1) / (1 + a1)``; used to initialise at equilibrium."""
        return (self.b0 + self.b1) / (1.0 + self.a1)


class FilterState(NamedTuple):
    """Past input and output of a first-order section."""

    u_prev: float
    y_prev: float


def discretize_first_order(
    num: tuple[float, float],
    den: tuple[float, float],
    dt: float,
    method: Discretization = Discretization.TUSTIN,
) -> FirstOrderCoeffs:
    """Discretize ``(num[0] s + num[1]) / (den[0] s + den[1])`` at sample time ``dt`` [s]."""
    import numpy as np  # design and analysis only: the loop process never imports numpy

    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    if den[0] <= 0.0 or den[1] < 0.0:
        raise ValueError(f"denominator {den!r} must be a stable first-order polynomial")
    from scipy import signal  # design time only: the loop process never imports scipy

    num_c = [num[1]] if num[0] == 0.0 else [num[0], num[1]]  # no leading zero for scipy
    numd, dend, _ = signal.cont2discrete((num_c, list(den)), dt, method=_SCIPY_METHOD[Discretization(method)])
    nd = np.atleast_1d(np.squeeze(np.asarray(numd, dtype=np.float64)))
    dd = np.atleast_1d(np.asarray(dend, dtype=np.float64))
    nd = np.concatenate([np.zeros(2 - nd.size), nd]) if nd.size < 2 else nd[-2:]
    scale = float(dd[0])
    return FirstOrderCoeffs(b0=float(nd[0]) / scale, b1=float(nd[1]) / scale, a1=float(dd[1]) / scale)


def q_filter(tau_q: float, dt: float, method: Discretization = Discretization.TUSTIN) -> FirstOrderCoeffs:
    """Q(s) = 1/(tau_Q s + 1), the DOB low-pass, ``tau_Q = 1/omega_Q`` [s]."""
    return discretize_first_order((0.0, 1.0), (tau_q, 1.0), dt, method)


def q_complement(tau_q: float, dt: float, method: Discretization = Discretization.TUSTIN) -> FirstOrderCoeffs:
    """1 - Q(s) = tau_Q s/(tau_Q s + 1), the high-pass applied to the DFM in the TFOB."""
    return discretize_first_order((tau_q, 0.0), (tau_q, 1.0), dt, method)


def q_motor_inverse(
    J: float, B: float, tau_q: float, dt: float, method: Discretization = Discretization.TUSTIN
) -> FirstOrderCoeffs:
    """Q(s) (J s + B), proper, from motor velocity [rad/s] to torque [Nm] (J, B output side)."""
    return discretize_first_order((J, B), (tau_q, 1.0), dt, method)


def first_order_init(c: FirstOrderCoeffs, u: float) -> FilterState:
    """State of a section that has seen the constant input ``u`` forever (steady state)."""
    return FilterState(u, c.dc_gain * u)


def first_order_step(c: FirstOrderCoeffs, s: FilterState, u: float) -> tuple[float, FilterState]:
    """One sample of the section: returns the output and the next state."""
    y = c.b0 * u + c.b1 * s.u_prev - c.a1 * s.y_prev
    return y, FilterState(u, y)


@dataclass(frozen=True, slots=True)
class VelocityCoeffs:
    """Backward-difference differentiator with optional first-order low-pass (Tustin).

    ``dt`` nominal sample time [s]; measured intervals are clamped to ``[dt_min, dt_max]`` [s]
    (a skipped cycle then still yields the right velocity, a clock glitch cannot blow it up).
    ``lp`` is None for the raw difference.
    """

    dt: float
    dt_min: float
    dt_max: float
    lp: FirstOrderCoeffs | None


class VelocityState(NamedTuple):
    """Last angle [rad] and time [s], last raw and filtered velocity [rad/s]."""

    theta_prev: float
    t_prev: float
    raw_prev: float
    omega_prev: float


def velocity_coeffs(
    dt: float,
    tau_v: float = 0.0,
    *,
    method: Discretization = Discretization.TUSTIN,
    dt_min_ratio: float = 0.25,
    dt_max_ratio: float = 4.0,
) -> VelocityCoeffs:
    """Precompute the differentiator for nominal ``dt`` [s] and low-pass ``tau_v`` [s] (0 = off)."""
    lp = q_filter(tau_v, dt, method) if tau_v > 0.0 else None
    return VelocityCoeffs(dt=dt, dt_min=dt * dt_min_ratio, dt_max=dt * dt_max_ratio, lp=lp)


def velocity_init(theta: float, t: float) -> VelocityState:
    """Start at rest at angle ``theta`` [rad], time ``t`` [s]."""
    return VelocityState(theta, t, 0.0, 0.0)


def velocity_step(c: VelocityCoeffs, s: VelocityState, t: float, theta: float) -> tuple[float, VelocityState]:
    """Velocity [rad/s] from angle ``theta`` [rad] sampled at time ``t`` [s]."""
    h = t - s.t_prev
    if not (h >= c.dt_min):  # also catches NaN
        h = c.dt_min if h > 0.0 else c.dt
    elif h > c.dt_max:
        h = c.dt_max
    raw = (theta - s.theta_prev) / h
    lp = c.lp
    omega = raw if lp is None else lp.b0 * raw + lp.b1 * s.raw_prev - lp.a1 * s.omega_prev
    return omega, fast_new(VelocityState, (theta, t, raw, omega))
