"""Measurement models: encoder quantization, the mechanical DFM error, seeded noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sea_daemon.sim.sensors import (
    GaussianNoise,
    dfm_error,
    motor_encoder_counts,
    quantize_floor,
    spring_deflection_measured,
    spring_encoder_step,
    wrap_angle,
    wrap_int32,
)


def test_motor_encoder_counts_are_the_floor_of_the_motor_side_angle() -> None:
    step = 2.0 * math.pi / 2000
    assert motor_encoder_counts(0.0, 2000) == 0
    assert motor_encoder_counts(0.999 * step, 2000) == 0
    assert motor_encoder_counts(1.001 * step, 2000) == 1
    assert motor_encoder_counts(-0.001 * step, 2000) == -1
    assert motor_encoder_counts(2.0 * math.pi * 3 + 1e-9, 8000) == 24000


def test_counters_wrap_like_a_signed_32_bit_register() -> None:
    assert wrap_int32(2**31) == -(2**31)
    assert wrap_int32(2**31 - 1) == 2**31 - 1
    assert wrap_int32(-(2**31) - 1) == 2**31 - 1


def test_spring_quantum_is_two_pi_over_two_to_the_bits() -> None:
    assert spring_encoder_step(19) == pytest.approx(1.1984224905356572e-05, rel=1e-15)
    q = spring_encoder_step(12)
    xs = np.linspace(-0.01, 0.01, 1001)
    values = np.array([quantize_floor(float(x), q) for x in xs])
    assert np.allclose(values / q, np.round(values / q), atol=1e-9)
    assert np.all(values <= xs + 1e-15) and np.all(xs - values < q)


def test_dfm_error_is_plus_minus_the_offset_with_the_force_direction() -> None:
    offset, width, k_s = 1.5, 0.3, 4950.0
    assert dfm_error(5.0, offset, width) == pytest.approx(offset, abs=1e-6)
    assert dfm_error(-5.0, offset, width) == pytest.approx(-offset, abs=1e-6)
    assert dfm_error(0.0, offset, width) == 0.0
    assert dfm_error(3.0, 0.0, width) == 0.0
    tau = np.linspace(-6.0, 6.0, 241)
    dfm = np.array([k_s * spring_deflection_measured(float(t), k_s, offset, width) for t in tau])
    assert np.all(np.diff(dfm) > 0.0)  # monotonic: a DFM loop stays well-posed through zero
    assert k_s * spring_deflection_measured(2.0, k_s, 0.0, width, noise=1e-4) == pytest.approx(
        2.0 + k_s * 1e-4
    )


def test_wrap_angle_maps_into_minus_pi_to_pi() -> None:
    assert wrap_angle(0.1) == 0.1
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)


def test_noise_is_reproducible_per_seed_and_has_the_configured_spread() -> None:
    a = GaussianNoise(np.random.default_rng(7), 0.02, block=100)
    b = GaussianNoise(np.random.default_rng(7), 0.02, block=100)
    xs = [a() for _ in range(5000)]
    assert xs == [b() for _ in range(5000)]
    assert all(type(x) is float for x in xs[:3])
    assert np.std(xs) == pytest.approx(0.02, rel=0.05)
    assert abs(np.mean(xs)) < 0.002
    rng = np.random.default_rng(7)
    silent = GaussianNoise(rng, 0.0)
    assert silent() == 0.0
    assert rng.standard_normal() == np.random.default_rng(7).standard_normal()  # no draw taken
    with pytest.raises(ValueError):
        GaussianNoise(rng, -1.0)
