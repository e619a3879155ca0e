"""Linear plant model of a series elastic actuator (SEA) and its analytic transfer functions.

Everything here is on the OUTPUT side of the gear unless a name ends in ``_motor``:
``J = J_m_motor * N**2``, ``B = B_m_motor * N**2``, output-side motor angle
``theta_m = theta_motor / N`` [rad], output-side motor torque ``tau_m = N * tau_motor`` [Nm].
Convert at the device boundary with :meth:`SeaModel.to_output_angle` and friends.

Plant (output side)::

    J theta_m'' + B theta_m' = tau_m - tau_s,   tau_s = K_s theta_s,   theta_s = theta_m - theta_l
    J_l theta_l'' + B_l theta_l' = tau_s        (free inertial load)
    theta_l = 0                                 (fixed output: the paper's bench, load held
                                                 through a torque sensor)

Transfer functions (paper, Section IV-B): ``P_m = 1/(J s + B)``, ``P_l = 1/(J_l s + B_l)``,
``T_s = theta_s/omega_m = 1/(s + K_s P_l)`` (``1/s`` for a fixed output) and the force loop
``P_cl = C_f K_s P_m T_s / (1 + (1 + C_f) K_s P_m T_s)``; with the reference fed forward
(``tau_m = tau_ref + C_f (tau_ref - tau_hat)``) the numerator becomes ``(1 + C_f) K_s P_m T_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


if TYPE_CHECKING:
    from scipy import signal

Poly: TypeAlias = "NDArray[np.float64]"

__all__ = [
    "PAPER_KD",
    "PAPER_KP",
    "PAPER_MODEL",
    "SeaModel",
    "closed_loop",
    "dfm_loop_discrete_poles",
    "h_ratio",
    "load_plant",
    "loop_gain",
    "motor_encoder_step",
    "motor_plant",
    "motor_to_spring_torque",
    "pd_tf",
    "spring_deflection_tf",
    "spring_encoder_step",
]


@dataclass(frozen=True, slots=True)
class SeaModel:
    """Physical SEA parameters; motor-side values as the datasheet gives them, N kept explicit.

    Units: ``J_m_motor`` [kg m^2] and ``B_m_motor`` [Nm s/rad] at the motor shaft, ``gear_ratio`` N
    [-], ``K_s`` [Nm/rad], ``J_l`` [kg m^2], ``B_l`` [Nm s/rad] at the output.
    """

    J_m_motor: float = 6.25e-5
    B_m_motor: float = 1.023e-4
    gear_ratio: float = 100.0
    K_s: float = 4950.0
    J_l: float = 0.216
    B_l: float = 0.0005

    def __post_init__(self) -> None:
        """Reject non-physical parameters early (config errors, not runtime errors)."""
        for name in ("J_m_motor", "gear_ratio", "K_s", "J_l"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SeaModel.{name} must be finite and > 0, got {value!r}")
        for name in ("B_m_motor", "B_l"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SeaModel.{name} must be finite and >= 0, got {value!r}")

    @property
    def J_out(self) -> float:
        """Motor inertia reflected to the output side, ``J_m N^2`` [kg m^2]."""
        return self.J_m_motor * self.gear_ratio**2

    @property
    def B_out(self) -> float:
        """Motor damping reflected to the output side, ``B_m N^2`` [Nm s/rad]."""
        return self.B_m_motor * self.gear_ratio**2

    def to_output_angle(self, theta_motor: float) -> float:
        """Motor-shaft angle [rad] to output-side motor angle ``theta_motor / N`` [rad]."""
        return theta_motor / self.gear_ratio

    def to_output_torque(self, tau_motor: float) -> float:
        """Motor-shaft torque [Nm] to output-side motor torque ``N tau_motor`` [Nm]."""
        return tau_motor * self.gear_ratio

    def to_motor_torque(self, tau_out: float) -> float:
        """Output-side motor torque [Nm] to the motor-shaft torque to command ``tau / N`` [Nm]."""
        return tau_out / self.gear_ratio


PAPER_MODEL = SeaModel()
"""The paper's Table I (cPEA): motor-side J_m, B_m, N = 100, K_s = 4950 Nm/rad, J_l = 0.216."""
PAPER_KP = 1.0
"""Paper's proportional force gain [-] (Nm of output-side motor torque per Nm of error)."""
PAPER_KD = 0.014
"""Paper's derivative force gain [s] (Nm per Nm/s of error rate)."""


def motor_encoder_step(counts_per_turn: float, gear_ratio: float) -> float:
    """Output-side motor-encoder quantum ``2 pi / (cpt N)`` [rad] for a motor-shaft encoder."""
    return 2.0 * math.pi / (counts_per_turn * gear_ratio)


def spring_encoder_step(bits: int) -> float:
    """Spring-deflection encoder quantum ``2 pi / 2^bits`` [rad]."""
    return 2.0 * math.pi / float(2**bits)


def h_ratio(motor_counts_per_turn: float, gear_ratio: float, spring_bits: int) -> float:
    """Paper's error ratio H = output-side motor step / spring step = ``2^bits / (cpt N)`` [-].

    ``counts_per_turn`` is what the decoder really delivers: the paper's H = 2.621 needs 2000
    (x1), with x4 quadrature (8000 counts) H = 0.655 (docs/tfob-notes.md, pitfall 3).
    """
    return motor_encoder_step(motor_counts_per_turn, gear_ratio) / spring_encoder_step(spring_bits)


def _poly(*coeffs: float) -> Poly:
    import numpy as np  # design and analysis only: the loop process never imports numpy

    return np.asarray(coeffs, dtype=np.float64)


def _as_poly(p: object) -> Poly:
    import numpy as np  # design and analysis only: the loop process never imports numpy

    return np.asarray(p, dtype=np.float64)


def motor_plant(model: SeaModel) -> signal.TransferFunction:
    """Output-side motor plant ``P_m = omega_m / (tau_m - tau_s) = 1/(J s + B)`` [rad/s per Nm]."""
    from scipy import signal  # design time only: the loop process never imports scipy

    return signal.TransferFunction([1.0], [model.J_out, model.B_out])


def load_plant(model: SeaModel) -> signal.TransferFunction:
    """Load plant ``P_l = omega_l / tau_s = 1/(J_l s + B_l)`` [rad/s per Nm]."""
    from scipy import signal  # design time only: the loop process never imports scipy

    return signal.TransferFunction([1.0], [model.J_l, model.B_l])


def _spring_nd(model: SeaModel, fixed_output: bool) -> tuple[Poly, Poly]:
    if fixed_output:
        return _poly(1.0), _poly(1.0, 0.0)
    # 1/(s + K_s/(J_l s + B_l)) = (J_l s + B_l)/(J_l s^2 + B_l s + K_s)
    return _poly(model.J_l, model.B_l), _poly(model.J_l, model.B_l, model.K_s)


def spring_deflection_tf(model: SeaModel, *, fixed_output: bool = True) -> signal.TransferFunction:
    """``T_s = theta_s / omega_m = 1/(s + K_s P_l)`` [s]; ``1/s`` when the output is held fixed."""
    from scipy import signal  # design time only: the loop process never imports scipy

    num, den = _spring_nd(model, fixed_output)
    return signal.TransferFunction(num, den)


def loop_gain(model: SeaModel, *, fixed_output: bool = True) -> tuple[Poly, Poly]:
    """Numerator and denominator (descending powers of s) of ``K_s P_m T_s`` [-]."""
    import numpy as np  # design and analysis only: the loop process never imports numpy

    ns, ds = _spring_nd(model, fixed_output)
    return model.K_s * ns, _as_poly(np.polymul(_poly(model.J_out, model.B_out), ds))


def pd_tf(kp: float, kd: float, tau_d: float = 0.0) -> tuple[Poly, Poly]:
    """Numerator and denominator of ``C_f = Kp + Kd s / (tau_d s + 1)`` (``tau_d`` [s])."""
    import numpy as np  # design and analysis only: the loop process never imports numpy

    return _as_poly(np.polyadd(kp * _poly(tau_d, 1.0), _poly(kd, 0.0))), _poly(tau_d, 1.0)


def motor_to_spring_torque(model: SeaModel, *, fixed_output: bool = True) -> signal.TransferFunction:
    """Open loop ``tau_s / tau_m = K_s P_m T_s / (1 + K_s P_m T_s)`` [-]."""
    import numpy as np  # design and analysis only: the loop process never imports numpy
    from scipy import signal  # design time only: the loop process never imports scipy

    nl, dl = loop_gain(model, fixed_output=fixed_output)
    return signal.TransferFunction(nl, np.polyadd(dl, nl))


def closed_loop(
    model: SeaModel,
    kp: float = PAPER_KP,
    kd: float = PAPER_KD,
    *,
    tau_d: float = 0.0,
    feedforward: bool = True,
    fixed_output: bool = True,
) -> signal.TransferFunction:
    """Force loop ``tau_s / tau_ref`` for a perfect estimate, PD ``C_f`` with optional feed-forward.

    Without feed-forward: ``C_f L / (1 + (1 + C_f) L)`` (paper eq. refT_single, DC gain
    ``Kp/(1+Kp)`` for a fixed output); with it: ``(1 + C_f) L / (1 + (1 + C_f) L)`` (DC gain 1),
    ``L = K_s P_m T_s``. The ``1 +`` in the denominator is the motor torque that reaches the
    spring directly, which the paper's PD form keeps.
    """
    import numpy as np  # design and analysis only: the loop process never imports numpy
    from scipy import signal  # design time only: the loop process never imports scipy

    nl, dl = loop_gain(model, fixed_output=fixed_output)
    nc, dc = pd_tf(kp, kd, tau_d)
    den = np.polyadd(np.polymul(dc, dl), np.polymul(np.polyadd(dc, nc), nl))
    num_c = np.polyadd(dc, nc) if feedforward else nc
    return signal.TransferFunction(np.polymul(num_c, nl), den)


def dfm_loop_discrete_poles(
    model: SeaModel,
    kp: float,
    kd: float,
    dt: float,
    *,
    fixed_output: bool = True,
    delay_samples: int = 0,
    use_motor_side_inertia: bool = False,
) -> NDArray[np.complex128]:
    """Poles of the sampled DFM-feedback PD loop: ZOH plant, backward-difference derivative.

    ``tau_m[k] = Kp e[k] + Kd (e[k] - e[k-1]) / dt`` with ``e = -K_s theta_s`` (reference zero),
    applied after ``delay_samples`` (0 or 1) samples. ``use_motor_side_inertia`` puts the raw
    motor-side ``J_m, B_m`` into the output-side loop: the gear-ratio mistake of docs/tfob-notes.md
    pitfall 1, unstable at 1 and 5 kHz. Stable iff all poles are inside the unit circle.
    """
    import numpy as np  # design and analysis only: the loop process never imports numpy
    from scipy import linalg  # design time only: the loop process never imports scipy

    J = model.J_m_motor if use_motor_side_inertia else model.J_out
    B = model.B_m_motor if use_motor_side_inertia else model.B_out
    K = model.K_s
    if fixed_output:
        # x = [theta_m, omega_m]; theta_s = theta_m
        A = np.array([[0.0, 1.0], [-K / J, -B / J]])
        Bc = np.array([[0.0], [1.0 / J]])
        cs = np.array([1.0, 0.0])
    else:
        # x = [theta_m, omega_m, theta_l, omega_l]; theta_s = theta_m - theta_l
        A = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-K / J, -B / J, K / J, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [K / model.J_l, 0.0, -K / model.J_l, -model.B_l / model.J_l],
            ]
        )
        Bc = np.array([[0.0], [1.0 / J], [0.0], [0.0]])
        cs = np.array([1.0, 0.0, -1.0, 0.0])
    n = A.shape[0]
    M = linalg.expm(np.block([[A, Bc], [np.zeros((1, n + 1))]]) * dt)
    Ad, Bd = M[:n, :n], M[:n, n:]
    # controller u = -K (kp + kd/dt) cs x + K (kd/dt) cs x_prev
    g0 = -K * (kp + kd / dt) * cs
    g1 = K * (kd / dt) * cs
    if delay_samples == 0:
        # z = [x, x_prev]
        top = np.hstack([Ad + Bd @ g0[None, :], Bd @ g1[None, :]])
        bot = np.hstack([np.eye(n), np.zeros((n, n))])
        Acl = np.vstack([top, bot])
    elif delay_samples == 1:
        # z = [x, x_prev, u_prev]: u computed at k is applied over [k+1, k+2]
        top = np.hstack([Ad, np.zeros((n, n)), Bd])
        mid = np.hstack([np.eye(n), np.zeros((n, n)), np.zeros((n, 1))])
        last = np.hstack([g0[None, :], g1[None, :], np.zeros((1, 1))])
        Acl = np.vstack([top, mid, last])
    else:
        raise ValueError("delay_samples must be 0 or 1")
    return np.asarray(np.linalg.eigvals(Acl), dtype=np.complex128)
