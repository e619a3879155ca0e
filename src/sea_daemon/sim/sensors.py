"""Measurement models of the simulated boards: quantization, noise and the mechanical DFM error.

Pure functions of the true state plus noise draws; the draws come from seeded numpy Generators
served as plain floats in blocks (one numpy call per few thousand samples, not per sample).

Mechanical error of the deformation measurement (docs/tfob-notes.md, pitfall 5). The spring encoder reads::

    theta_s_meas = tau_t / K_s + (mech_offset / K_s) tanh(tau_t / mech_offset_width) + noise + bias

so ``DFM = K_s theta_s_meas`` equals the transmitted torque ``tau_t`` plus an offset that tends
to ``+mech_offset`` for positive and ``-mech_offset`` for negative torque, changing sign over about
``mech_offset_width`` around zero (like gear play crossed in the direction of the force). The
dynamics and the torque sensor see the true ``tau_t``. The sign is chosen so that the DFM stays
monotonic in ``tau_t`` (slope ``1 + mech_offset/mech_offset_width`` at zero); the opposite sign
with the default 1 N m over 0.3 N m would make the DFM decrease through zero and a DFM loop
unstable there.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "INT32_MAX",
    "GaussianNoise",
    "dfm_error",
    "motor_encoder_counts",
    "quantize_floor",
    "spring_deflection_measured",
    "spring_encoder_step",
    "wrap_angle",
    "wrap_int32",
]

TWO_PI = 2.0 * math.pi
INT32_MAX = 2**31 - 1


class GaussianNoise:
    """Zero-mean Gaussian noise of standard deviation `std`, drawn in blocks, served as floats.

    With ``std == 0`` it returns 0.0 without drawing, so switching one source off does not shift
    the random stream of another (each source gets its own Generator)."""

    __slots__ = ("_block", "_buf", "_i", "_rng", "std")

    def __init__(self, rng: np.random.Generator, std: float, block: int = 4096) -> None:
        if not (math.isfinite(std) and std >= 0.0):
            raise ValueError(f"noise std must be finite and >= 0, got {std!r}")
        self._rng = rng
        self.std = float(std)
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        """One draw [same unit as std]."""
        if self.std == 0.0:
            return 0.0
        i = self._i
        if i >= len(self._buf):
            self._buf = (self._rng.standard_normal(self._block) * self.std).tolist()
            i = 0
        self._i = i + 1
        return self._buf[i]


def quantize_floor(x: float, step: float) -> float:
    """Value an encoder of quantum `step` reports for `x`: ``floor(x / step) * step``."""
    return math.floor(x / step) * step


def wrap_int32(n: int) -> int:
    """Wrap an integer into a signed 32-bit counter (counts since power-up roll over)."""
    return ((n + 2**31) & 0xFFFFFFFF) - 2**31


def wrap_angle(x: float) -> float:
    """Wrap an angle [rad] into [-pi, pi) as an absolute encoder does."""
    if -math.pi <= x < math.pi:
        return x
    return (x + math.pi) % TWO_PI - math.pi


def motor_encoder_counts(angle_motor: float, counts_per_turn: int) -> int:
    """PositionCounts for a MOTOR-side angle [rad]: ``floor(angle * cpt / 2 pi)``, int32 wrap."""
    return wrap_int32(math.floor(angle_motor * counts_per_turn / TWO_PI))


def spring_encoder_step(bits: int) -> float:
    """Spring encoder quantum ``2 pi / 2^bits`` [rad]."""
    return TWO_PI / float(1 << bits)


def dfm_error(torque: float, mech_offset: float, width: float) -> float:
    """Mechanical DFM error [N m] at transmitted torque `torque` [N m] (module docstring)."""
    if mech_offset == 0.0:
        return 0.0
    return mech_offset * math.tanh(torque / width)


def spring_deflection_measured(
    torque: float, stiffness: float, mech_offset: float, width: float, noise: float = 0.0
) -> float:
    """Unquantized spring-encoder angle [rad] for transmitted `torque` [N m] (module docstring)."""
    return (torque + dfm_error(torque, mech_offset, width)) / stiffness + noise
