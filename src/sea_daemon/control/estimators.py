"""Transmission-force estimators of the paper: DFM, mDOB and TFOB (all output side, Nm).

* DFM: ``tau_dfm = K_s^n theta_s - offset`` (+ optional correction hook, e.g. a lookup table
  fitted against a torque sensor).
* mDOB: ``tau_mdob = Q tau_m - Q (J s + B) omega_m``: spring torque = motor torque minus what
  the motor inertia and damping absorb (the physically right sign, docs/tfob-notes.md). ``Q (J s + B)``
  is proper, so omega is differentiated only once (inside the filter), never twice.
* TFOB: ``tau_tfob = tau_mdob + (1 - Q) tau_dfm``, both with the same ``omega_Q``. Since the
  discretized ``1 - Q`` equals ``1 - Q_d`` exactly (Tustin and ZOH are linear in the transfer
  function), it is computed as ``tau_dfm - Q_d tau_dfm``.

``tau_m`` fed to the observers is the output-side command that was APPLIED during the interval
ending at this sample (the previous cycle's final command): with a zero-order-hold drive the
current measurement depends only on it.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from sea_daemon.control.filters import (
    Discretization,
    FirstOrderCoeffs,
    q_filter,
    q_motor_inverse,
)
from sea_daemon.control.model import SeaModel
from sea_daemon.control.records import fast_new

__all__ = [
    "DfmCorrection",
    "DfmParams",
    "LookupTableCorrection",
    "MdobState",
    "ObserverCoeffs",
    "TfobState",
    "dfm",
    "mdob_init",
    "mdob_step",
    "observer_coeffs",
    "tfob_init",
    "tfob_step",
]


class DfmCorrection(Protocol):
    """Correction hook: maps spring deflection [rad] and the linear DFM torque [Nm] to Nm."""

    def __call__(self, theta_s: float, tau_linear: float) -> float:
        """Return the corrected spring torque [Nm]."""
        ...


@dataclass(frozen=True, slots=True)
class LookupTableCorrection:
    """Additive correction ``tau + delta(theta_s)``, piecewise linear in theta_s, held at ends.

    ``theta_s`` [rad] strictly increasing breakpoints, ``delta`` [Nm] the correction at each.
    """

    theta_s: tuple[float, ...]
    delta: tuple[float, ...]

    def __post_init__(self) -> None:
        """Validate breakpoints once so the per-sample call cannot fail."""
        if len(self.theta_s) != len(self.delta) or len(self.theta_s) < 2:
            raise ValueError("lookup table needs >= 2 breakpoints and equal lengths")
        if any(b <= a for a, b in zip(self.theta_s, self.theta_s[1:], strict=False)):
            raise ValueError("lookup table breakpoints must be strictly increasing")

    @classmethod
    def from_points(cls, theta_s: Sequence[float], delta: Sequence[float]) -> LookupTableCorrection:
        """Build from any float sequences (e.g. a calibration fit)."""
        return cls(tuple(float(x) for x in theta_s), tuple(float(x) for x in delta))

    def __call__(self, theta_s: float, tau_linear: float) -> float:
        """Return ``tau_linear + delta(theta_s)`` [Nm]."""
        xs = self.theta_s
        ds = self.delta
        if theta_s <= xs[0]:
            return tau_linear + ds[0]
        if theta_s >= xs[-1]:
            return tau_linear + ds[-1]
        i = bisect.bisect_right(xs, theta_s)
        x0, x1 = xs[i - 1], xs[i]
        w = (theta_s - x0) / (x1 - x0)
        return tau_linear + ds[i - 1] + w * (ds[i] - ds[i - 1])


@dataclass(frozen=True, slots=True)
class DfmParams:
    """DFM calibration: nominal stiffness ``K_s`` [Nm/rad], ``offset`` [Nm], optional hook."""

    K_s: float
    offset: float = 0.0
    correction: DfmCorrection | None = None


def dfm(p: DfmParams, theta_s: float) -> float:
    """Deformation-based force measurement ``K_s theta_s - offset`` (+ correction) [Nm]."""
    tau = p.K_s * theta_s - p.offset
    corr = p.correction
    return tau if corr is None else corr(theta_s, tau)


@dataclass(frozen=True, slots=True)
class ObserverCoeffs:
    """Precomputed mDOB/TFOB filters for one ``omega_q`` [rad/s] and ``dt`` [s].

    ``q`` is Q(s) (applied to tau_m and to the DFM), ``qm`` is Q(s)(J s + B) (applied to omega_m)
    with the output-side J [kg m^2] and B [Nm s/rad] of the model.
    """

    q: FirstOrderCoeffs
    qm: FirstOrderCoeffs
    omega_q: float
    dt: float
    method: Discretization


def observer_coeffs(
    model: SeaModel,
    omega_q: float,
    dt: float,
    method: Discretization = Discretization.TUSTIN,
) -> ObserverCoeffs:
    """Compute the observer filters once; ``omega_q`` is the Q cut-off [rad/s] (2 pi 5 for 5 Hz)."""
    if not omega_q > 0.0:
        raise ValueError(f"omega_q must be > 0 rad/s, got {omega_q!r}")
    tau_q = 1.0 / omega_q
    return ObserverCoeffs(
        q=q_filter(tau_q, dt, method),
        qm=q_motor_inverse(model.J_out, model.B_out, tau_q, dt, method),
        omega_q=omega_q,
        dt=dt,
        method=Discretization(method),
    )


class MdobState(NamedTuple):
    """Past inputs/outputs of ``Q tau_m`` [Nm] and ``Q (J s + B) omega_m`` [rad/s -> Nm]."""

    tau_m_prev: float
    q_tau_prev: float
    omega_prev: float
    q_omega_prev: float


def mdob_init(tau_m: float = 0.0, omega_m: float = 0.0, B: float = 0.0) -> MdobState:
    """Equilibrium state: constant applied torque ``tau_m`` [Nm], constant ``omega_m`` [rad/s]."""
    return MdobState(tau_m, tau_m, omega_m, B * omega_m)


def mdob_step(c: ObserverCoeffs, s: MdobState, tau_m: float, omega_m: float) -> tuple[MdobState, float]:
    """One mDOB sample: applied torque ``tau_m`` [Nm], velocity ``omega_m`` [rad/s] -> Nm."""
    q = c.q
    qm = c.qm
    q_tau = q.b0 * tau_m + q.b1 * s.tau_m_prev - q.a1 * s.q_tau_prev
    q_om = qm.b0 * omega_m + qm.b1 * s.omega_prev - qm.a1 * s.q_omega_prev
    return MdobState(tau_m, q_tau, omega_m, q_om), q_tau - q_om


class TfobState(NamedTuple):
    """mDOB state plus the past input/output of ``Q tau_dfm`` [Nm]."""

    tau_m_prev: float
    q_tau_prev: float
    omega_prev: float
    q_omega_prev: float
    dfm_prev: float
    q_dfm_prev: float


def tfob_init(tau_dfm: float, omega_m: float = 0.0, B: float = 0.0) -> TfobState:
    """Seed so that mDOB = TFOB = ``tau_dfm`` [Nm]: as if the motor had balanced the spring."""
    return TfobState(tau_dfm + B * omega_m, tau_dfm + B * omega_m, omega_m, B * omega_m, tau_dfm, tau_dfm)


def tfob_step(
    c: ObserverCoeffs, s: TfobState, tau_m: float, omega_m: float, tau_dfm: float
) -> tuple[TfobState, float, float]:
    """One TFOB sample; returns (state, tau_mdob [Nm], tau_tfob [Nm]) sharing one omega_Q."""
    q = c.q
    qm = c.qm
    q_tau = q.b0 * tau_m + q.b1 * s.tau_m_prev - q.a1 * s.q_tau_prev
    q_om = qm.b0 * omega_m + qm.b1 * s.omega_prev - qm.a1 * s.q_omega_prev
    q_dfm = q.b0 * tau_dfm + q.b1 * s.dfm_prev - q.a1 * s.q_dfm_prev
    mdob = q_tau - q_om
    return (
        fast_new(TfobState, (tau_m, q_tau, omega_m, q_om, tau_dfm, q_dfm)),
        mdob,
        mdob + tau_dfm - q_dfm,
    )
