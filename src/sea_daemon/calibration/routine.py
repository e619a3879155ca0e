"""`sea calibrate`: the steps, their plain-language lines, the aborts and the result.

1. tare: enabled at zero torque, the torque sensor's and spring encoder's zero offsets;
2. spring: slow triangle torque ramps both ways -> K_s, the direction-dependent offset and its
   width, hysteresis, nonlinearity, drive torque gain and Coulomb friction, a DFM lookup table;
3. motor model: a multisine around a preload each way -> J_m, B_m (motor side) by an
   output-error fit, validated on the other record and cross-checked on the encoder;
4. noise: encoder quanta and noise at rest -> H (from resolutions and from measurement);
5. omega_Q: the control core's variance criterion on the identified model (+ paper curves);
6. output: the calibration file and its report (only now is anything written).

The torque is commanded open loop (Kp = Kd = 0, the reference fed forward): the bench holds the
output through the torque sensor, so the motor cannot run away, the identification input is
exactly the designed one, and no estimator built on the very parameters being identified is in
the loop. The safety supervisor stays active. Any trip, Ctrl-C, missing torque sensor or poor
fit stops the actuator (zero torque, drive disabled) and raises `CalibrationAbort`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import sea_daemon
from sea_daemon.assembly import model_from_config, time_constant_s
from sea_daemon.calibration import fit as fits
from sea_daemon.calibration.rig import MEASUREMENT_DELAY, CalibrationAbort, Columns, Rig
from sea_daemon.calibration_store import Calibration, hardware_of, protocol_string
from sea_daemon.config import Config
from sea_daemon.control.law import make_law
from sea_daemon.control.model import SeaModel, motor_encoder_step, spring_encoder_step
from sea_daemon.control.reference import SegmentKind
from sea_daemon.control.tuning import (
    PaperCurves,
    Recommendation,
    paper_condition_curves,
    predict_tfob_rmse,
    recommend_omega_q,
)
from sea_daemon.profiles import Profile, Segment

__all__ = [
    "STEPS",
    "CalibrationResult",
    "NullReporter",
    "Plan",
    "Reporter",
    "Thresholds",
    "Tuning",
    "calibration_config",
    "excitation_profile",
    "multisine_peak",
    "plan_for",
    "profile_rows",
    "ramp_profile",
    "run_calibration",
    "tare_profile",
]

STEPS = ("tare", "spring", "motor model", "noise", "omega_Q", "output")


class Reporter:
    """Where the routine tells what it is doing: a plain line per step, progress, results."""

    def step(self, index: int, name: str, why: str) -> None:
        """Step `index` (1-based) of `STEPS` starts; `why` says what it does and why."""

    def progress(self, fraction: float) -> None:
        """Fraction [0, 1] of the running step's motion done."""

    def info(self, text: str) -> None:
        """A result line."""

    def warn(self, text: str) -> None:
        """Something the user should look at; the routine goes on."""


class NullReporter(Reporter):
    """Says nothing (tests, --json without a terminal)."""


@dataclass(frozen=True, slots=True)
class Plan:
    """Amplitudes [N m], rates [N m/s], durations [s] and the excitation band [Hz]."""

    tare_s: float = 2.0
    ramp_torque: float = 6.0
    ramp_rate: float = 2.0
    ramp_cycles: int = 2
    preload: float = 3.0
    excitation_amplitude: float = 0.6
    excitation_s: float = 8.0
    excitation_band_hz: tuple[float, float] = (0.5, 30.0)
    excitation_spacing_hz: float = 0.5
    settle_s: float = 1.0
    validation: bool = True

    @property
    def motion_s(self) -> float:
        """Simulated or real seconds the motion takes (without bring-up)."""
        ramps = 1.0 + self.ramp_cycles * 4.0 * self.ramp_torque / self.ramp_rate
        one = 0.5 + self.settle_s + self.excitation_s + 0.5 + 0.3
        return self.tare_s + ramps + one * (2 if self.validation else 1)


@dataclass(frozen=True, slots=True)
class Thresholds:
    """When a fit is too poor to trust (the routine aborts rather than write it)."""

    spring_residual_max: float = 0.25
    """Spring model residual RMS [N m]."""
    spring_rel_sigma_max: float = 0.02
    motor_vaf_min: float = 0.95
    motor_validation_vaf_min: float = 0.90
    motor_rel_sigma_max: float = 0.10
    stale_fraction_max: float = 0.05
    """Fraction of cycles whose torque-sensor sample is missing or stale."""


def plan_for(cfg: Config, *, quick: bool = False, torque: float | None = None) -> Plan:
    """The default plan within the config's limits; `quick` halves the motion (tests)."""
    lim = cfg.limits
    k_nominal = cfg.actuator.spring_stiffness
    amplitude = min(
        6.0,
        0.3 * lim.torque_max,
        0.5 * lim.deflection_max * k_nominal,
    )
    if torque is not None:
        amplitude = min(torque, 0.5 * lim.torque_max, 0.8 * lim.deflection_max * k_nominal)
    # the lightly damped resonance amplifies the multisine about 5x (simulator): 0.07 of the ramp
    # amplitude around half of it keeps the torque on one side of zero (the gear off its play)
    plan = Plan(ramp_torque=amplitude, preload=0.5 * amplitude, excitation_amplitude=0.07 * amplitude)
    if quick:
        plan = dataclasses.replace(plan, tare_s=1.0, ramp_cycles=1, excitation_s=4.0, validation=False)
    return plan


def calibration_config(cfg: Config) -> Config:
    """The config the routine runs the engine with: open-loop torque, DFM, no calibration loaded."""
    control = dataclasses.replace(cfg.control, estimator="dfm", kp=0.0, kd=0.0, ki=0.0, feedforward=True)
    return dataclasses.replace(cfg, control=control, calibration="")


# -- profiles --------------------------------------------------------------------------------


def tare_profile(plan: Plan) -> Profile:
    """Zero torque for the tare."""
    return Profile(
        "calibrate-tare", "zero torque", (Segment("hold", {"duration": plan.tare_s, "value": 0.0}),)
    )


def ramp_profile(plan: Plan) -> Profile:
    """Slow triangle torque ramps to +-ramp_torque and back, `ramp_cycles` times."""
    a, r = plan.ramp_torque, plan.ramp_rate
    cycle = (
        Segment("ramp", {"duration": a / r, "start": 0.0, "end": a}),
        Segment("ramp", {"duration": 2.0 * a / r, "start": a, "end": -a}),
        Segment("ramp", {"duration": a / r, "start": -a, "end": 0.0}),
    )
    segs = (
        Segment("hold", {"duration": 0.5, "value": 0.0}),
        *(cycle * plan.ramp_cycles),
        Segment("hold", {"duration": 0.5, "value": 0.0}),
    )
    return Profile("calibrate-ramps", "slow triangle torque ramps", segs)


def excitation_profile(plan: Plan, sign: float, seed: int, rate_hz: float = 1000.0) -> Profile:
    """A multisine around a preload of sign `sign`, ramped in from and out to zero torque.

    Its samples at `rate_hz` (the loop's rate) peak at exactly `plan.excitation_amplitude`
    from the preload, the excitation the plan was tuned for: a planned multisine is
    offset + amplitude * mean_i sin(w_i t + phase_i), whose peak over the segment is well under
    `amplitude` for many components with random phases, so the amplitude is divided by that
    actual peak, computed from the plan's own frequencies and phases (`multisine_peak`).
    """
    p = sign * plan.preload
    lo, hi = plan.excitation_band_hz
    step = plan.excitation_spacing_hz
    freqs = [float(f) for f in np.arange(lo, hi + 0.5 * step, step)]

    def profile(amplitude: float) -> Profile:
        multisine = {"duration": plan.excitation_s, "amplitude": amplitude, "frequencies": freqs}
        segs = (
            Segment("ramp", {"duration": 0.5, "start": 0.0, "end": p}),
            Segment("hold", {"duration": plan.settle_s, "value": p}),
            Segment("multisine", {**multisine, "offset": p, "seed": seed}),
            Segment("ramp", {"duration": 0.5, "start": p, "end": 0.0}),
            Segment("hold", {"duration": 0.3, "value": 0.0}),
        )
        name = f"calibrate-excitation{'+' if sign > 0 else '-'}"
        return Profile(name, "multisine around a preload", segs)

    peak = multisine_peak(profile(1.0), rate_hz)
    return profile(plan.excitation_amplitude / peak if peak > 0.0 else plan.excitation_amplitude)


def multisine_peak(profile: Profile, rate_hz: float) -> float:
    """max |value - offset| / amplitude of `profile`'s first multisine segment over its samples
    at `rate_hz`, i.e. the peak of mean_i sin(w_i t + phase_i) for t = k / rate_hz, with the
    frequencies and phases its plan really plays (0.0 without a multisine; O(samples x sines))."""
    plan = profile.plan(rate_hz)
    seg = next((s for s in plan.segments if s.kind == SegmentKind.MULTISINE), None)
    if seg is None:
        return 0.0
    w = np.asarray(seg.params[2::2], dtype=float)
    phase = np.asarray(seg.params[3::2], dtype=float)
    peak = 0.0
    chunk = max(1, 2**20 // w.size)  # bounds the (samples x sines) array to about 8 MB
    for k0 in range(0, seg.samples, chunk):
        t = np.arange(k0, min(seg.samples, k0 + chunk)) * plan.dt
        wave = np.mean(np.sin(t[:, None] * w + phase), axis=1)
        peak = max(peak, float(np.max(np.abs(wave))))
    return peak


# -- helpers ---------------------------------------------------------------------------------


def profile_rows(cols: Columns) -> Columns:
    """The rows of the profile itself plus the trailing rows that still measure its effect."""
    idx = np.flatnonzero(cols["profile_cycle"] >= 0)
    if idx.size == 0:
        raise CalibrationAbort("the profile produced no telemetry rows")
    sl = slice(int(idx[0]), min(cols["t"].size, int(idx[-1]) + 1 + MEASUREMENT_DELAY))
    return {k: v[sl] for k, v in cols.items()}


def _fresh(cols: Columns, rate_hz: float) -> np.ndarray[Any, Any]:
    """Rows whose torque-sensor sample is present and fresh (at most 1.5 periods old)."""
    age = cols["age_tsensor_us"] * 1e-6
    return np.asarray(np.isfinite(cols["tau_sensor"]) & (age <= 1.5 / rate_hz + 1e-9), dtype=bool)


def _shift(x: np.ndarray[Any, Any], k: int) -> np.ndarray[Any, Any]:
    """x delayed by k rows (the first k rows repeat x[0])."""
    if k <= 0:
        return x
    return np.concatenate([np.repeat(x[:1], k), x[:-k]])


def _check_sensor(cols: Columns, rate_hz: float, step: str, limit: float) -> np.ndarray[Any, Any]:
    fresh = _fresh(cols, rate_hz)
    if not np.any(np.isfinite(cols["tau_sensor"])):
        raise CalibrationAbort(f"{step}: no TORQUE_FB frames from the torque sensor")
    stale = 1.0 - float(np.mean(fresh))
    if stale > limit:
        raise CalibrationAbort(
            f"{step}: {stale:.1%} of the torque-sensor samples are missing or stale "
            f"(at most {limit:.0%} allowed): check the sensor and the bus"
        )
    return fresh


def _est(
    e: fits.Estimate, nominal: float | None = None, residual: float | None = None, **extra: Any
) -> dict[str, Any]:
    out: dict[str, Any] = {"value": e.value, "sigma": e.sigma, "unit": e.unit}
    if nominal is not None:
        out["nominal"] = nominal
    if residual is not None:
        out["residual_rms"] = residual
    out.update(extra)
    return out


@dataclass(frozen=True, slots=True)
class Tuning:
    """The omega_Q choice [Hz] and the predicted TFOB estimation RMSEs [N m] around it."""

    omega_q_hz: float
    criterion_hz: float
    kick_limit_hz: float
    predicted_rmse: float
    predicted_rmse_min: float
    predicted_rmse_nominal: float
    predicted_dfm_rmse: float
    nominal_hz: float


def kick_limit_hz(cfg: Config, model: SeaModel) -> float:
    """Largest omega_Q [Hz] whose one-count motor-encoder kick stays under the slew step.

    Above it the slew limiter rectifies the kicks into a limit cycle of the TFOB-PD loop
    (`control.loop_analysis`); computed for the daemon's own law with the identified model."""
    from sea_daemon.assembly import law_params
    from sea_daemon.control.loop_analysis import kick_limited_omega_q

    params = dataclasses.replace(law_params(cfg), model=model)
    return kick_limited_omega_q(make_law(params)) / (2.0 * math.pi)


@dataclass
class CalibrationResult:
    """Everything the routine found, the data behind it, and the calibration record."""

    cfg: Config
    plan: Plan
    tare: fits.Tare
    spring: fits.SpringFit
    statics: fits.DriveStatics
    coulomb: fits.Estimate
    motor: fits.MotorFit
    encoder_check: tuple[float, float, float]
    noise: fits.NoiseLevels
    recommendation: Recommendation
    tuning: Tuning
    paper: list[PaperCurves]
    table: tuple[tuple[float, ...], tuple[float, ...]] | None
    table_residual: float
    calibration: Calibration
    elapsed_s: float
    ramps: Columns
    excitation: Columns
    validation: Columns | None
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The identified values for `--json` (path keys added by the command)."""
        return {
            "actuator_id": self.calibration.actuator_id,
            "id": self.calibration.id,
            "K_s": self.spring.K_s.value,
            "J_m": self.motor.J_m.value,
            "B_m": self.motor.B_m.value,
            "offset": self.spring.offset.value,
            "offset_width": self.spring.offset_width.value,
            "dfm_offset": self.spring.dfm_offset,
            "coulomb_motor": self.coulomb.value / self.cfg.actuator.gear_ratio,
            "omega_q_hz": self.tuning.omega_q_hz,
            "H": self.noise.H,
            "H_resolution": self.noise.H_resolution,
            "sigma": {
                "K_s": self.spring.K_s.sigma,
                "J_m": self.motor.J_m.sigma,
                "B_m": self.motor.B_m.sigma,
                "offset_width": self.spring.offset_width.sigma,
            },
            "elapsed_s": self.elapsed_s,
            "warnings": list(self.warnings),
        }


# -- the routine -----------------------------------------------------------------------------


def run_calibration(
    rig: Rig,
    cfg: Config,
    *,
    plan: Plan | None = None,
    thresholds: Thresholds | None = None,
    reporter: Reporter | None = None,
    protocol_version: tuple[int, int] = (1, 0),
    write: Callable[[CalibrationResult], None] | None = None,
) -> CalibrationResult:
    """Run every step on `rig` (already built, not started) and return the result.

    `cfg` is the nominal config (its actuator section is the starting point). The actuator is
    always left at zero torque and disabled, and the rig closed; on any abort nothing is
    written (`write`, called last, writes the files).
    """
    plan = plan or plan_for(cfg)
    th = thresholds or Thresholds()
    rep = reporter or NullReporter()
    try:
        result = _steps(rig, cfg, plan, th, rep, protocol_version)
        rig.safe_stop()
        if rig.stop.is_set():
            raise CalibrationAbort("interrupted (Ctrl-C)", interrupted=True)
        if write is not None:
            rep.step(
                6, STEPS[5], "writing the calibration file and its report (temporary files, then rename)"
            )
            write(result)
        return result
    except KeyboardInterrupt as exc:
        raise CalibrationAbort("interrupted (Ctrl-C)", interrupted=True) from exc
    except fits.FitError as exc:
        raise CalibrationAbort(f"fit failed: {exc}") from exc
    finally:
        rig.safe_stop()
        rig.close()


def _steps(
    rig: Rig, cfg: Config, plan: Plan, th: Thresholds, rep: Reporter, protocol_version: tuple[int, int]
) -> CalibrationResult:
    a = cfg.actuator
    rate = rig.rate_hz
    dt_s = 1.0 / rate
    n2 = a.gear_ratio**2
    warnings: list[str] = []

    def warn(text: str) -> None:
        warnings.append(text)
        rep.warn(text)

    # 1 tare ---------------------------------------------------------------------------------
    rep.step(
        1,
        STEPS[0],
        "enabling the drive at zero torque and averaging the torque sensor and the spring encoder "
        f"for {plan.tare_s:g} s: their readings now are the zero offsets every later fit subtracts",
    )
    rig.start()
    rest = profile_rows(rig.run(tare_profile(plan), progress=rep.progress))
    fresh = _check_sensor(rest, rate, "tare", th.stale_fraction_max)
    keep = fresh & (rest["t"] >= rest["t"][0] + min(0.2, 0.2 * plan.tare_s))
    tare = fits.tare(rest["tau_sensor"][keep], rest["theta_s"][keep], rest["theta_m"][keep])
    rep.info(
        f"torque sensor zero {tare.tsensor_offset.value:+.4f} N m (std {tare.tsensor_std:.4f}), spring zero "
        f"{tare.spring_offset.value * 1e6:+.1f} urad (std {tare.spring_std * 1e6:.1f} urad)"
    )

    # 2 spring -------------------------------------------------------------------------------
    rep.step(
        2,
        STEPS[1],
        f"slow triangle torque ramps to +-{plan.ramp_torque:g} N m at {plan.ramp_rate:g} N m/s, "
        f"{plan.ramp_cycles} cycle(s): the spring reading against the torque sensor gives K_s and the "
        "offset that flips with the force direction (the error the TFOB exists to remove)",
    )
    ramps = profile_rows(
        rig.run(ramp_profile(plan), progress=rep.progress, torque_limit=1.5 * plan.ramp_torque)
    )
    fresh_r = _check_sensor(ramps, rate, "spring ramps", th.stale_fraction_max)
    tau_r = ramps["tau_sensor"] - tare.tsensor_offset.value
    loading = _shift(np.sign(np.gradient(ramps["tau_ref"])), MEASUREMENT_DELAY)
    spring = fits.fit_spring(
        np.where(fresh_r, ramps["theta_s"], np.nan), np.where(fresh_r, tau_r, np.nan), loading
    )
    u_mid = 0.5 * (
        _shift(ramps["tau_cmd"], MEASUREMENT_DELAY) + _shift(ramps["tau_cmd"], MEASUREMENT_DELAY + 1)
    )
    statics = fits.fit_drive_statics(u_mid, np.where(fresh_r, tau_r, np.nan), loading)
    rep.info(
        f"K_s {spring.K_s.value:.1f} +- {spring.K_s.sigma:.1f} N m/rad (nominal {a.spring_stiffness:g}, "
        f"{_pct(spring.K_s.value, a.spring_stiffness)}); offset {spring.offset.value:+.3f} N m over a "
        f"width of {spring.offset_width.value:.3f} N m; residual {spring.residual_rms:.3f} N m RMS "
        f"(straight line {spring.linear_residual_rms:.3f}); nonlinearity {spring.nonlinearity:.2%} of span"
    )
    if spring.residual_rms > th.spring_residual_max or spring.K_s.rel > th.spring_rel_sigma_max:
        raise CalibrationAbort(
            f"spring fit too poor to trust: residual {spring.residual_rms:.3f} N m RMS (limit "
            f"{th.spring_residual_max}), K_s uncertainty {spring.K_s.rel:.1%} (limit "
            f"{th.spring_rel_sigma_max:.0%}); check the sensor mounting and the spring encoder"
        )
    if abs(statics.gain.value - 1.0) > 0.05:
        warn(f"the drive delivers {statics.gain.value:.3f} x the commanded torque: check k_t and its mode")
    table = fits.dfm_table(spring)
    table_res = (
        fits.dfm_table_residual(table, spring, ramps["theta_s"][fresh_r], tau_r[fresh_r])
        if table
        else math.nan
    )
    _check_stop(rig)

    # 3 motor model --------------------------------------------------------------------------
    rep.step(
        3,
        STEPS[2],
        f"a multisine of {plan.excitation_amplitude:g} N m, {plan.excitation_band_hz[0]:g}-"
        f"{plan.excitation_band_hz[1]:g} Hz, around +-{plan.preload:g} N m: the fixed-output model "
        "fitted to the torque sensor gives the motor-side J_m and B_m that the mDOB inside the TFOB needs",
    )
    limit = plan.preload + max(8.0 * plan.excitation_amplitude, 0.5 * plan.ramp_torque)
    exc = profile_rows(
        rig.run(excitation_profile(plan, 1.0, 1, rate), progress=rep.progress, torque_limit=limit)
    )
    fresh_e = _check_sensor(exc, rate, "excitation", th.stale_fraction_max)
    loaded = exc["tau_ref"] >= 0.5 * plan.preload  # the hold and the multisine, not the ramps in/out
    if float(np.nanmin(exc["tau_sensor"][loaded])) < 0.0:
        warn("the excitation crossed zero torque (through any gear play): lower --torque")
    val: Columns | None = None
    validation: tuple[np.ndarray[Any, Any], np.ndarray[Any, Any], np.ndarray[Any, Any] | None] | None = None
    if plan.validation:
        val = profile_rows(
            rig.run(excitation_profile(plan, -1.0, 2, rate), progress=rep.progress, torque_limit=limit)
        )
        fresh_v = _check_sensor(val, rate, "validation excitation", th.stale_fraction_max)
        validation = (val["tau_cmd"], val["tau_sensor"] - tare.tsensor_offset.value, fresh_v)
    j_nom, b_nom = a.motor_inertia_motor * n2, a.motor_damping_motor * n2
    k_fit = spring.K_s.value
    guess = (math.sqrt(k_fit / j_nom), b_nom / (2.0 * math.sqrt(k_fit * j_nom)))
    # Coulomb friction from the ramps: what is left of the rising/falling difference after the
    # viscous part B theta' (theta' = ramp rate / K_s)
    viscous = b_nom * plan.ramp_rate / k_fit
    coulomb0 = fits.Estimate(statics.coulomb.value - viscous, statics.coulomb.sigma, "N m")
    motor = fits.fit_motor(
        exc["tau_cmd"],
        exc["tau_sensor"] - tare.tsensor_offset.value,
        dt_s,
        spring.K_s,
        a.gear_ratio,
        guess=guess,
        fresh=fresh_e,
        validation=validation,
        coulomb=coulomb0,
    )
    coulomb = fits.Estimate(
        statics.coulomb.value - motor.B_out * plan.ramp_rate / k_fit, statics.coulomb.sigma, "N m"
    )
    enc = fits.fit_motor_encoder(
        exc["tau_cmd"], exc["tau_sensor"] - tare.tsensor_offset.value, exc["theta_m"], dt_s, motor.delay
    )
    rep.info(
        f"J_m {motor.J_m.value:.4g} +- {motor.J_m.sigma:.2g} kg m^2 "
        f"({_pct(motor.J_m.value, a.motor_inertia_motor)}"
        f" vs nominal), B_m {motor.B_m.value:.4g} +- {motor.B_m.sigma:.2g} N m s/rad "
        f"({_pct(motor.B_m.value, a.motor_damping_motor)}); "
        f"resonance {motor.natural_frequency_hz.value:.2f} Hz, "
        f"damping ratio {motor.damping_ratio.value:.4f}; fit VAF {motor.vaf:.2%}"
        + (f", validation VAF {motor.validation_vaf:.2%}" if plan.validation else "")
        + f"; encoder cross-check J {enc[0] / motor.J_out:.3f}x, B {enc[1] / motor.B_out:.3f}x"
    )
    poor = []
    if motor.vaf < th.motor_vaf_min:
        poor.append(f"VAF {motor.vaf:.1%} < {th.motor_vaf_min:.0%}")
    if plan.validation and not motor.validation_vaf >= th.motor_validation_vaf_min:
        poor.append(f"validation VAF {motor.validation_vaf:.1%} < {th.motor_validation_vaf_min:.0%}")
    if motor.J_m.rel > th.motor_rel_sigma_max or motor.B_m.rel > 2.5 * th.motor_rel_sigma_max:
        poor.append(f"uncertainty J_m {motor.J_m.rel:.1%}, B_m {motor.B_m.rel:.1%}")
    if poor:
        raise CalibrationAbort("motor-model fit too poor to trust: " + "; ".join(poor))
    for name, ratio in (("J", enc[0] / motor.J_out), ("B", enc[1] / motor.B_out)):
        if not 0.8 < ratio < 1.25:
            warn(f"the encoder equation-error {name} differs from the sensor fit by {ratio:.2f}x (backlash?)")
    _check_stop(rig)

    # 4 noise --------------------------------------------------------------------------------
    rep.step(
        4,
        STEPS[3],
        "encoder quanta from the ramps and noise from the tare at rest; H, the motor-to-spring "
        "angle error ratio, sets how far the TFOB can beat the DFM",
    )
    q_m = motor_encoder_step(float(a.motor_encoder_counts_per_turn), a.gear_ratio)
    q_s = spring_encoder_step(a.spring_encoder_bits)
    noise = fits.noise_levels(
        (rest["theta_m"][keep], rest["theta_s"][keep], rest["tau_sensor"][keep]),
        (ramps["theta_m"], ramps["theta_s"], ramps["tau_sensor"]),
        q_m,
        q_s,
    )
    rep.info(
        f"motor encoder quantum {noise.motor_quantum * 1e6:.2f} urad (config {q_m * 1e6:.2f}), spring "
        f"{noise.spring_quantum * 1e6:.2f} urad (config {q_s * 1e6:.2f}), torque sensor noise "
        f"{noise.tsensor_rest_std:.4f} N m; H {noise.H:.3f} measured, "
        f"{noise.H_resolution:.3f} from resolutions"
    )
    for name, obs, conf in (("motor", noise.motor_quantum, q_m), ("spring", noise.spring_quantum, q_s)):
        if not 0.9 < obs / conf < 1.1:
            warn(f"the {name} encoder's observed quantum is {obs / conf:.2f}x the configured resolution")

    # 5 omega_Q ------------------------------------------------------------------------------
    rep.step(
        5,
        STEPS[4],
        "the control core's criterion on the identified model: the TFOB bandwidth whose predicted "
        "force-estimation error (offset through 1-Q plus encoder noise through Q) is smallest",
    )
    model = dataclasses.replace(
        model_from_config(cfg), J_m_motor=motor.J_m.value, B_m_motor=motor.B_m.value, K_s=spring.K_s.value
    )  # the identified actuator
    vel_tau = time_constant_s(cfg.control.velocity_filter_hz)
    tuning_args: dict[str, Any] = {
        "dt": dt_s,
        "motor_counts_per_turn": float(a.motor_encoder_counts_per_turn),
        "spring_bits": a.spring_encoder_bits,
        "offset_nm": abs(spring.offset.value),
        "offset_width_nm": spring.offset_width.value,
        "spring_noise_sd": spring.K_s.value * noise.spring_noise_beyond_quantization,
        "velocity_tau": vel_tau,
    }
    rec = recommend_omega_q(model, **tuning_args)
    refs: dict[str, Any] = {"ref_freqs_hz": (0.2, 0.5, 1.0), "ref_amps_nm": (2.0, 4.0, 6.0)}
    limit_hz = kick_limit_hz(cfg, model)
    chosen_hz = min(rec.omega_q_hz, limit_hz)
    tuning = Tuning(
        omega_q_hz=chosen_hz,
        criterion_hz=rec.omega_q_hz,
        kick_limit_hz=limit_hz,
        predicted_rmse=predict_tfob_rmse(model, 2.0 * math.pi * chosen_hz, **refs, **tuning_args).total,
        predicted_rmse_min=float(np.min(rec.rmse)),
        predicted_rmse_nominal=predict_tfob_rmse(
            model, 2.0 * math.pi * cfg.control.omega_q_hz, **refs, **tuning_args
        ).total,
        predicted_dfm_rmse=rec.dfm_rmse,
        nominal_hz=cfg.control.omega_q_hz,
    )
    grid = 2.0 * math.pi * np.logspace(-1, 1.5, 40)
    paper = [
        paper_condition_curves(model, grid, H=h, dt=dt_s, fixed_output=True)
        for h in sorted({round(noise.H_resolution, 6), round(noise.H, 6)})
    ]
    capped = (
        f", capped at {limit_hz:.2f} Hz where a one-count encoder kick reaches the slew step"
        if chosen_hz < rec.omega_q_hz
        else ""
    )
    rep.info(
        f"omega_Q {chosen_hz:.2f} Hz (criterion minimum {rec.omega_q_hz:.2f} Hz{capped}): predicted TFOB "
        f"estimation RMSE {tuning.predicted_rmse:.3f} N m (minimum {tuning.predicted_rmse_min:.3f}; at the "
        f"configured {cfg.control.omega_q_hz:g} Hz {tuning.predicted_rmse_nominal:.3f}; "
        f"DFM {rec.dfm_rmse:.3f})"
    )
    if not rec.interior:
        warn("the omega_Q criterion has no interior optimum (no offset for the TFOB to remove?)")

    calibration = _record(
        rig,
        cfg,
        plan,
        protocol_version,
        tare,
        spring,
        statics,
        coulomb,
        motor,
        enc,
        noise,
        rec,
        tuning,
        table,
        table_res,
        warnings,
    )
    return CalibrationResult(
        cfg=cfg,
        plan=plan,
        tare=tare,
        spring=spring,
        statics=statics,
        coulomb=coulomb,
        motor=motor,
        encoder_check=enc,
        noise=noise,
        recommendation=rec,
        tuning=tuning,
        paper=paper,
        table=table,
        table_residual=table_res,
        calibration=calibration,
        elapsed_s=rig.elapsed,
        ramps=ramps,
        excitation=exc,
        validation=val,
        warnings=warnings,
    )


def _check_stop(rig: Rig) -> None:
    if rig.stop.is_set():
        raise CalibrationAbort("interrupted (Ctrl-C)", interrupted=True)


def _pct(value: float, nominal: float) -> str:
    return f"{(value / nominal - 1.0):+.1%}" if nominal else "n/a"


def _record(
    rig: Rig,
    cfg: Config,
    plan: Plan,
    protocol_version: tuple[int, int],
    tare: fits.Tare,
    spring: fits.SpringFit,
    statics: fits.DriveStatics,
    coulomb: fits.Estimate,
    motor: fits.MotorFit,
    enc: tuple[float, float, float],
    noise: fits.NoiseLevels,
    rec: Recommendation,
    tuning: Tuning,
    table: tuple[tuple[float, ...], tuple[float, ...]] | None,
    table_res: float,
    warnings: list[str],
) -> Calibration:
    """The calibration record of one run."""
    a = cfg.actuator
    n = a.gear_ratio
    created = dt.datetime.now(dt.UTC).replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ")
    apply = {
        "actuator.spring_stiffness": round(spring.K_s.value, 3),
        "actuator.motor_inertia_motor": float(f"{motor.J_m.value:.6g}"),
        "actuator.motor_damping_motor": float(f"{motor.B_m.value:.6g}"),
        "control.dfm_offset": round(spring.dfm_offset, 5),
        "control.omega_q_hz": round(tuning.omega_q_hz, 3),
    }
    params = {
        "K_s": _est(spring.K_s, a.spring_stiffness, spring.residual_rms),
        "offset": _est(
            spring.offset, None, spring.residual_rms, note="direction-dependent DFM offset amplitude"
        ),
        "offset_width": _est(spring.offset_width, None, spring.residual_rms, note="tanh width of its flip"),
        "hysteresis": _est(
            spring.hysteresis, None, spring.residual_rms, note="flips with the loading direction"
        ),
        "dfm_offset": {
            "value": spring.dfm_offset,
            "sigma": spring.K_s.value * spring.zero.sigma,
            "unit": "N m",
        },
        "spring_zero": _est(spring.zero),
        "J_m": _est(motor.J_m, a.motor_inertia_motor, motor.residual_rms, side="motor"),
        "B_m": _est(motor.B_m, a.motor_damping_motor, motor.residual_rms, side="motor"),
        "coulomb_motor": _est(
            fits.Estimate(coulomb.value / n, coulomb.sigma / n, "N m"),
            None,
            None,
            side="motor",
            source="slow ramps",
        ),
        "drive_torque_gain": _est(statics.gain, 1.0, None),
        "natural_frequency_hz": _est(motor.natural_frequency_hz),
        "damping_ratio": _est(motor.damping_ratio),
        "tsensor_offset": _est(tare.tsensor_offset),
        "spring_tare": _est(tare.spring_offset),
        "H": {"value": noise.H, "unit": "", "source": "observed quanta and noise at rest"},
        "H_resolution": {"value": noise.H_resolution, "unit": "", "source": "configured resolutions"},
        "omega_q_hz": {"value": tuning.omega_q_hz, "unit": "Hz", "nominal": cfg.control.omega_q_hz},
    }
    data: dict[str, Any] = {
        "source": rig.source,
        "firmware": rig.versions(),
        "duration_s": round(rig.elapsed, 3),
        "parameters": params,
        "quality": {
            "spring_residual_rms": spring.residual_rms,
            "spring_linear_residual_rms": spring.linear_residual_rms,
            "spring_nonlinearity": spring.nonlinearity,
            "spring_samples": spring.n,
            "spring_effective_samples": spring.n_eff,
            "motor_residual_rms": motor.residual_rms,
            "motor_vaf": motor.vaf,
            "motor_validation_rms": motor.validation_rms,
            "motor_validation_vaf": motor.validation_vaf,
            "motor_delay_samples": motor.delay,
            "encoder_check_J_ratio": enc[0] / motor.J_out,
            "encoder_check_B_ratio": enc[1] / motor.B_out,
            "encoder_check_residual_rms": enc[2],
        },
        "noise": {
            "motor_quantum": noise.motor_quantum,
            "spring_quantum": noise.spring_quantum,
            "tsensor_quantum": noise.tsensor_quantum,
            "motor_rest_std": noise.motor_rest_std,
            "spring_rest_std": noise.spring_rest_std,
            "tsensor_rest_std": noise.tsensor_rest_std,
            "spring_noise_beyond_quantization": noise.spring_noise_beyond_quantization,
        },
        "tuning": {**dataclasses.asdict(tuning), "interior_optimum": rec.interior},
        "plan": dataclasses.asdict(plan),
        "warnings": list(warnings),
    }
    if table is not None:
        data["dfm_table"] = {
            "theta_s": list(table[0]),
            "delta": list(table[1]),
            "residual_rms": table_res,
            "applied": False,
            "note": "DFM correction (control.estimators.LookupTableCorrection); the daemon does not apply it",
        }
    return Calibration(
        actuator_id=a.id,
        created=created,
        protocol_version=protocol_string(protocol_version),
        package_version=sea_daemon.__version__,
        hardware=hardware_of(cfg),
        apply=apply,
        data=data,
    )


def result_paths(out_dir: str | Path, actuator_id: str) -> tuple[Path, Path]:
    """(calibration file, report directory) for an actuator under `out_dir`."""
    base = Path(out_dir)
    return base / f"{actuator_id}.yaml", base / f"{actuator_id}-report"
