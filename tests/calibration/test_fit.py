"""The pure calibration fits on the recorded simulator bench (tests/data/calibration)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from calib_helpers import Bench, loading

from sea_daemon.calibration import fit as fits
from sea_daemon.control.estimators import DfmParams, LookupTableCorrection, dfm
from sea_daemon.control.model import h_ratio

DT = 1e-3


def _spring(bench: Bench) -> fits.SpringFit:
    r = bench.records["ramps"]
    return fits.fit_spring(r["theta_s"], r["tau_sensor"], loading(r["tau_ref"]))


def test_recorded_bench_is_the_documented_miscalibration(bench: Bench) -> None:
    """The nominal config the data was recorded from is off the truth by the documented amounts."""
    t, n = bench.truth, bench.nominal
    assert n["spring_stiffness"] / t["spring_stiffness"] == pytest.approx(1.10)
    assert n["motor_inertia_motor"] / t["motor_inertia_motor"] == pytest.approx(1.20)
    assert n["motor_damping_motor"] / t["motor_damping_motor"] == pytest.approx(1.20)
    assert t["mech_offset"] == 1.0 and t["mech_offset_width"] == 0.3
    # stored as integer counts: every reading is an exact multiple of its quantum
    th = bench.records["ramps"]["theta_s"] / bench.meta["spring_quantum"]
    np.testing.assert_allclose(th, np.round(th), atol=1e-6)


def test_tare_finds_zero_offsets_and_sensor_noise(bench: Bench) -> None:
    r = bench.records["tare"]
    tare = fits.tare(r["tau_sensor"], r["theta_s"], r["theta_m"])
    assert (
        abs(tare.tsensor_offset.value - bench.truth["tsensor_offset"]) < 4 * tare.tsensor_offset.sigma + 1e-3
    )
    assert tare.tsensor_std == pytest.approx(bench.truth["tsensor_noise_std"], rel=0.1)
    assert tare.spring_std == 0.0 and tare.motor_std == 0.0  # quantized, noise-free encoders at rest
    assert tare.n == r["tau_sensor"].size


def test_spring_fit_recovers_stiffness_and_offset(bench: Bench) -> None:
    s = _spring(bench)
    t = bench.truth
    assert s.K_s.value == pytest.approx(t["spring_stiffness"], rel=0.002)  # done-when: 2 %
    assert s.offset.value == pytest.approx(t["mech_offset"], rel=0.01)
    assert s.offset_width.value == pytest.approx(t["mech_offset_width"], rel=0.03)  # done-when: 20 %
    assert abs(s.hysteresis.value) < 0.01  # the simulator's offset follows the force, not the motion
    # the uncertainties are honest: the truth lies within 4 sigma
    assert abs(s.K_s.value - t["spring_stiffness"]) < 4 * s.K_s.sigma
    assert abs(s.offset_width.value - t["mech_offset_width"]) < 4 * s.offset_width.sigma
    # the residual is the quantization and sensor noise, far below the straight line's
    assert s.residual_rms < 0.05 < 0.4 < s.linear_residual_rms
    assert s.nonlinearity < 0.005
    assert s.n_eff < s.n


def test_spring_fit_on_a_linear_spring_reports_no_offset() -> None:
    rng = np.random.default_rng(3)
    tau = np.interp(np.arange(12_000) * DT, [0, 3, 9, 12], [0.0, 6.0, -6.0, 0.0])
    q = 2 * math.pi / 2**19
    theta = np.floor(fits.spring_model(tau, 3000.0, 0.0, 0.0, 2e-5) / q) * q
    s = fits.fit_spring(theta, tau + rng.normal(0, 0.01, tau.size), np.sign(np.gradient(tau)))
    assert s.offset.value == 0.0 and s.offset_width.value == 0.0
    assert s.K_s.value == pytest.approx(3000.0, rel=1e-3)
    assert fits.dfm_table(s) is None


def test_spring_fit_refuses_ramps_that_do_not_cross_zero() -> None:
    tau = np.linspace(1.0, 6.0, 5000)
    with pytest.raises(fits.FitError, match="cross zero"):
        fits.fit_spring(tau / 4950.0, tau, np.ones_like(tau))


def test_dfm_table_removes_the_offset_through_the_control_lookup(bench: Bench) -> None:
    """The table drives control.estimators.LookupTableCorrection: DFM error 1 N m -> quantization."""
    s = _spring(bench)
    table = fits.dfm_table(s)
    assert table is not None
    r = bench.records["ramps"]
    plain = DfmParams(K_s=s.K_s.value, offset=s.dfm_offset)
    corrected = DfmParams(s.K_s.value, s.dfm_offset, LookupTableCorrection.from_points(*table))
    e_plain = np.array([dfm(plain, x) for x in r["theta_s"]]) - r["tau_sensor"]
    e_corr = np.array([dfm(corrected, x) for x in r["theta_s"]]) - r["tau_sensor"]
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(e_plain) > 0.9
    assert rms(e_corr) < 0.06
    assert fits.dfm_table_residual(table, s, r["theta_s"], r["tau_sensor"]) == pytest.approx(
        rms(e_corr), rel=0.05
    )


def test_drive_statics_unity_gain_no_friction_on_the_simulator(bench: Bench) -> None:
    r = bench.records["ramps"]
    u_mid = 0.5 * (np.roll(r["tau_cmd"], 1) + np.roll(r["tau_cmd"], 2))
    st = fits.fit_drive_statics(u_mid, r["tau_sensor"], loading(r["tau_ref"]))
    assert st.gain.value == pytest.approx(1.0, abs=0.002)
    # what is left is the viscous B theta' = 1.023 * 2 / 4950 N m of the motion itself
    assert abs(st.coulomb.value) < 2e-3


def test_drive_statics_recover_a_known_coulomb_friction() -> None:
    rng = np.random.default_rng(5)
    u = np.interp(np.arange(20_000) * DT, [0, 5, 15, 20], [0.0, 6.0, -6.0, 0.0])
    d = np.sign(np.gradient(u))
    tau = 0.98 * u - 0.15 * d + 0.02 + rng.normal(0, 0.02, u.size)
    st = fits.fit_drive_statics(u, tau, d)
    assert st.gain.value == pytest.approx(0.98, abs=1e-3)
    assert st.coulomb.value == pytest.approx(0.15, abs=3 * st.coulomb.sigma + 1e-3)
    assert st.bias.value == pytest.approx(0.02, abs=3 * st.bias.sigma + 1e-3)


def _motor(bench: Bench, guess_scale: float = 1.0, shift: int = 0) -> fits.MotorFit:
    n = bench.nominal
    k = fits.Estimate(bench.truth["spring_stiffness"], 1.0, "N m/rad")
    j = n["motor_inertia_motor"] * n["gear_ratio"] ** 2
    b = n["motor_damping_motor"] * n["gear_ratio"] ** 2
    guess = (guess_scale * math.sqrt(k.value / j), b / (2 * math.sqrt(k.value * j)))
    pos, neg = bench.records["exc_pos"], bench.records["exc_neg"]

    def y(r: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate(
            [np.full(shift, r["tau_sensor"][0]), r["tau_sensor"][: r["tau_sensor"].size - shift]]
        )

    return fits.fit_motor(
        pos["tau_cmd"], y(pos), DT, k, n["gear_ratio"], guess=guess, validation=(neg["tau_cmd"], y(neg), None)
    )


def test_motor_fit_recovers_inertia_and_damping_from_a_20_percent_off_guess(bench: Bench) -> None:
    m = _motor(bench)
    t = bench.truth
    assert m.J_m.value == pytest.approx(t["motor_inertia_motor"], rel=0.01)  # done-when: 10 %
    assert m.B_m.value == pytest.approx(t["motor_damping_motor"], rel=0.02)  # done-when: 10 %
    assert m.delay == 1  # the protocol's one-cycle measurement delay, found by the fit
    assert m.vaf > 0.999 and m.validation_vaf > 0.999
    assert m.residual_rms == pytest.approx(bench.truth["tsensor_noise_std"], rel=0.15)  # only sensor noise
    assert m.gain.value == pytest.approx(1.0, abs=0.002)
    wn = math.sqrt(t["spring_stiffness"] / (t["motor_inertia_motor"] * t["gear_ratio"] ** 2))
    assert m.natural_frequency_hz.value == pytest.approx(wn / (2 * math.pi), rel=0.005)


def test_motor_fit_converges_from_a_guess_twice_too_high(bench: Bench) -> None:
    """The ARX start makes the output-error fit independent of the nominal guess."""
    m = _motor(bench, guess_scale=2.0)
    assert m.J_m.value == pytest.approx(bench.truth["motor_inertia_motor"], rel=0.01)


def test_motor_fit_finds_an_extra_measurement_delay(bench: Bench) -> None:
    m = _motor(bench, shift=1)
    assert m.delay == 2
    assert m.B_m.value == pytest.approx(bench.truth["motor_damping_motor"], rel=0.05)


def test_encoder_equation_error_cross_check_agrees(bench: Bench) -> None:
    r = bench.records["exc_pos"]
    J, B, rms = fits.fit_motor_encoder(r["tau_cmd"], r["tau_sensor"], r["theta_m"], DT, delay=1)
    n2 = bench.truth["gear_ratio"] ** 2
    assert J / n2 == pytest.approx(bench.truth["motor_inertia_motor"], rel=0.02)
    assert B / n2 == pytest.approx(bench.truth["motor_damping_motor"], rel=0.10)
    assert rms < 0.1


def test_noise_levels_and_H(bench: Bench) -> None:
    rest, moving = bench.records["tare"], bench.records["ramps"]
    qm, qs = bench.meta["motor_quantum"], bench.meta["spring_quantum"]
    nz = fits.noise_levels(
        (rest["theta_m"], rest["theta_s"], rest["tau_sensor"]),
        (moving["theta_m"], moving["theta_s"], moving["tau_sensor"]),
        qm,
        qs,
    )
    assert nz.motor_quantum == pytest.approx(qm) and nz.spring_quantum == pytest.approx(qs)
    assert nz.tsensor_quantum == pytest.approx(0.001)
    assert nz.H_resolution == pytest.approx(h_ratio(2000, 100, 19))  # 2.62144, the paper's value
    assert math.isclose(nz.H, nz.H_resolution, rel_tol=1e-9)  # noise-free encoders: quantization only
    assert nz.spring_noise_beyond_quantization == 0.0


def test_noise_levels_see_spring_noise_beyond_quantization() -> None:
    rng = np.random.default_rng(2)
    q = 1e-5
    moving = np.floor(np.linspace(0, 1e-3, 5000) / q) * q
    rest = np.floor((1e-4 + rng.normal(0, 3e-5, 2000)) / q) * q
    nz = fits.noise_levels((moving[:2000] * 0, rest, rest * 0), (moving * 3, moving, moving), 3 * q, q)
    assert nz.spring_noise_beyond_quantization == pytest.approx(3e-5, rel=0.1)
    assert nz.H_resolution > nz.H  # a noisier spring encoder: the motor side looks relatively better


def test_effective_samples_white_and_correlated() -> None:
    rng = np.random.default_rng(1)
    white = rng.normal(size=20_000)
    assert fits.effective_samples(white) == pytest.approx(20_000, rel=0.1)
    ar = np.empty(20_000)
    ar[0] = 0.0
    e = rng.normal(size=20_000)
    for k in range(1, ar.size):
        ar[k] = 0.9 * ar[k - 1] + e[k]
    # integrated autocorrelation time of AR(1): (1 + rho) / (1 - rho) = 19
    assert fits.effective_samples(ar) == pytest.approx(20_000 / 19, rel=0.3)


def test_observed_quantum() -> None:
    q = 2 * math.pi / 2**19
    x = np.floor(np.linspace(-1e-3, 1e-3, 4000) / q) * q
    assert fits.observed_quantum(x) == pytest.approx(q)
    assert math.isnan(fits.observed_quantum(np.zeros(10)))


def test_fits_refuse_too_little_data() -> None:
    with pytest.raises(fits.FitError):
        fits.tare(np.full(5, np.nan), np.zeros(5), np.zeros(5))
    with pytest.raises(fits.FitError):
        fits.fit_motor(
            np.zeros(100), np.zeros(100), DT, fits.Estimate(4950.0, 1.0), 100.0, guess=(89.0, 0.01)
        )
