"""`sea report RUN`: metrics and plots of a recorded run, computed from its files alone.

Reads a run folder (telemetry.csv + meta.json, see service/recorder.py) and computes, over the
profile's cycles: RMSE of tracking (reference - torque sensor) and of each estimate against the
torque sensor; per segment the tracking RMSE, each hold/step's steady-state error, each level
change's step metrics (rise 10-90 %, overshoot, settling into a 2 % band), each sine's gain and
phase; for a chirp the measured frequency response (H1 = csd / welch, with coherence) against
the analytic closed loop of `control.model.closed_loop`. When the loop computed its own metrics
(meta.json "loop_metrics") they are compared with the file's. PNG plots: time series, estimate
vs measured, error spectra, and the Bode plot of a chirp run.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import signal

from sea_daemon.config import Config, config_from_mapping
from sea_daemon.errors import SeaError
from sea_daemon.plotting import (
    COLORS,
    ESTIMATE_LABELS,
    ESTIMATOR_COLUMNS,
    ZORDER,
    fed_back,
    new_figure,
    scale_error_axis,
    signal_limits,
)
from sea_daemon.profiles import ESTIMATES, STEADY_FRACTION, Profile, SegmentSpan, profile_from_mapping

Array = npt.NDArray[np.float64]
#: Settling band: this fraction of the step size, or 3 sensor-noise sigmas if larger.
SETTLE_FRACTION = 0.02
#: Smallest level change [N m] analysed as a step response.
STEP_MIN = 1e-6
#: Frequency-response points with at least this coherence are compared with the model.
COHERENCE_MIN = 0.9


class ReportError(SeaError):
    """A run folder is missing, incomplete or unreadable."""

    exit_code = 65


@dataclass
class Run:
    """One recorded run: its folder, metadata and telemetry columns."""

    directory: Path
    meta: dict[str, Any]
    data: dict[str, Array]

    @property
    def rate_hz(self) -> float:
        """The loop rate the run was recorded at [Hz]."""
        rate = self.meta.get("rate_hz")
        if rate:
            return float(rate)
        t = self.data["t"]
        return 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1000.0

    @property
    def config(self) -> Config:
        """The daemon's config at record time."""
        return config_from_mapping(self.meta.get("config", {}), str(self.directory / "meta.json"))

    @property
    def profile(self) -> Profile | None:
        """The profile that ran, if the recording was a profile run."""
        spec = self.meta.get("profile_spec")
        if not spec:
            return None
        return profile_from_mapping(spec, str(self.meta.get("profile_source", "<recorded profile>")))


def find_run(name: str | Path, recording_dir: str | Path = "runs") -> Path:
    """A run folder from a path, a name under `recording_dir`, or "latest"."""
    path = Path(name)
    if path.is_dir():
        return path
    root = Path(recording_dir)
    if str(name) in ("latest", "last"):
        runs = [p for p in root.glob("*") if (p / "telemetry.csv").exists()] if root.is_dir() else []
        if not runs:
            raise ReportError(f"no recorded runs under {root}")
        return max(runs, key=lambda p: (p / "telemetry.csv").stat().st_mtime)
    if (root / str(name)).is_dir():
        return root / str(name)
    raise ReportError(f"no run folder {name!r} (looked in . and {root})")


def load_run(directory: str | Path) -> Run:
    """Load a run folder; the telemetry loads in one numpy call (names from the header row)."""
    d = Path(directory)
    csv = d / "telemetry.csv"
    if not csv.exists():
        raise ReportError(f"{d}: no telemetry.csv (not a run folder)")
    try:
        meta: dict[str, Any] = json.loads((d / "meta.json").read_text()) if (d / "meta.json").exists() else {}
    except ValueError as exc:
        raise ReportError(f"{d / 'meta.json'}: {exc}") from exc
    table: Any = np.genfromtxt(csv, delimiter=",", names=True, dtype=np.float64)
    if table.size == 0 or table.dtype.names is None:
        raise ReportError(f"{csv}: no rows")
    table = np.atleast_1d(table)
    names: tuple[str, ...] = table.dtype.names or ()
    data = {str(name): np.asarray(table[str(name)], dtype=np.float64) for name in names}
    return Run(d, meta, data)


# -- metrics ------------------------------------------------------------------------------------


def _rms(x: Array) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _mean(x: Array) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else None


def _profile_rows(run: Run) -> npt.NDArray[np.bool_]:
    pc = run.data.get("profile_cycle")
    if pc is not None and np.any(pc >= 0):
        return np.asarray(pc >= 0)
    return np.ones(run.data["t"].size, dtype=bool)


def overall_metrics(d: dict[str, Array], rows: npt.NDArray[np.bool_]) -> dict[str, Any]:
    """RMSE of tracking and of each estimate against the sensor over `rows` [N m]."""
    sensor = d["tau_sensor"][rows]
    ok = np.isfinite(sensor)
    return {
        "samples": int(np.count_nonzero(ok)),
        "rmse_tracking": _rms((d["tau_ref"][rows] - sensor)[ok]),
        "rmse_estimate": {name: _rms((d[name][rows] - sensor)[ok]) for name in ESTIMATES if name in d},
    }


def _by_cycle(d: dict[str, Array], rows: npt.NDArray[np.bool_]) -> tuple[Array, dict[str, Array]]:
    k = np.asarray(d["profile_cycle"][rows], dtype=np.float64)
    return k, {name: v[rows] for name, v in d.items()}


def segment_metrics(run: Run, spans: list[SegmentSpan]) -> list[dict[str, Any]]:
    """Per segment: tracking RMSE, steady-state error (hold/step), step metrics and sine fits."""
    rows = run.data["profile_cycle"] >= 0
    k, d = _by_cycle(run.data, rows)
    dt = 1.0 / run.rate_hz
    out: list[dict[str, Any]] = []
    prev_level: float | None = 0.0  # a profile starts from rest
    prev_final: float | None = None
    for sp in spans:
        sel = (k >= sp.start) & (k < sp.stop)
        ref, sensor = d["tau_ref"][sel], d["tau_sensor"][sel]
        item: dict[str, Any] = {
            "index": sp.index,
            "repetition": sp.repetition,
            "kind": sp.kind,
            "start_s": sp.start * dt,
            "duration_s": (sp.stop - sp.start) * dt,
            "samples": int(np.count_nonzero(sel)),
            "rmse_tracking": _rms(ref - sensor),
            "rmse_estimate": {name: _rms(d[name][sel] - sensor) for name in ESTIMATES if name in d},
        }
        final = None
        if sp.level is not None:
            steady = sel & (k >= sp.steady_start)
            item["level"] = sp.level
            item["steady_state_error"] = _mean(d["tau_ref"][steady] - d["tau_sensor"][steady])
            final = _mean(d["tau_sensor"][steady])
            # a step response only after a constant level (a hold or step, or the start)
            before = prev_level
            if before is not None and abs(sp.level - before) > STEP_MIN and final is not None:
                y0 = prev_final if prev_final is not None else before
                noise = float(np.nanstd(d["tau_sensor"][steady])) if np.any(steady) else 0.0
                item["step"] = step_response(
                    (k[sel] - sp.start) * dt, sensor, y0, final, sp.level - before, noise
                )
        if sp.frequency is not None:
            item["frequency"] = sp.frequency
            item.update(sine_fit((k[sel] - sp.start) * dt, ref, sensor, sp.frequency))
        out.append(item)
        prev_level = sp.level
        prev_final = final
    return out


def step_response(
    t: Array, y: Array, y0: float, y_final: float, ref_step: float, noise: float
) -> dict[str, Any]:
    """Rise time 10-90 % [s], overshoot [% of the step], settling time [s] and band [N m].

    `t` from the step [s], `y` the measured torque, `y0` the level before and `y_final` the
    steady level after [N m]; the settling band is 2 % of the step or 3 noise sigmas.
    """
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    delta = y_final - y0
    sign = 1.0 if ref_step >= 0 else -1.0
    out: dict[str, Any] = {"from": y0, "to": y_final, "reference_step": ref_step}
    if t.size == 0 or abs(delta) < 1e-9:
        return out
    frac = (y - y0) / delta
    i10 = np.flatnonzero(frac >= 0.1)
    i90 = np.flatnonzero(frac >= 0.9)
    out["rise_time_s"] = float(t[i90[0]] - t[i10[0]]) if i10.size and i90.size else None
    peak = float(np.max(sign * (y - y_final)))
    out["overshoot_pct"] = max(0.0, peak) / abs(delta) * 100.0
    out["overshoot"] = max(0.0, peak)
    band = max(SETTLE_FRACTION * abs(delta), 3.0 * noise)
    outside = np.flatnonzero(np.abs(y - y_final) > band)
    out["settling_band"] = band
    if not outside.size:
        out["settling_time_s"] = 0.0
    elif outside[-1] + 1 < t.size:
        out["settling_time_s"] = float(t[outside[-1] + 1])
    else:
        out["settling_time_s"] = None  # never settled within the segment
    return out


def sine_fit(t: Array, ref: Array, y: Array, f: float) -> dict[str, Any]:
    """Gain and phase [deg] of the measured torque against the reference at `f` [Hz].

    Least-squares fit of a sin + b cos + c to each, skipping the first period (transient).
    """
    ok = np.isfinite(y) & (t >= min(1.0 / f, 0.5 * (t[-1] if t.size else 0.0)))
    if np.count_nonzero(ok) < 8:
        return {}
    w = 2.0 * math.pi * f
    basis = np.column_stack([np.sin(w * t[ok]), np.cos(w * t[ok]), np.ones(np.count_nonzero(ok))])
    cr = np.linalg.lstsq(basis, ref[ok], rcond=None)[0]
    cy = np.linalg.lstsq(basis, y[ok], rcond=None)[0]
    zr, zy = complex(cr[0], cr[1]), complex(cy[0], cy[1])
    if abs(zr) < 1e-12:
        return {}
    h = zy / zr
    return {"gain": abs(h), "phase_deg": math.degrees(math.atan2(h.imag, h.real)), "amplitude": abs(zy)}


def model_response(cfg: Config, meta: dict[str, Any], freqs: Array) -> npt.NDArray[np.complex128]:
    """The analytic closed loop tau_s / tau_ref (perfect estimate) at `freqs` [Hz]."""
    from sea_daemon.assembly import model_from_config, time_constant_s
    from sea_daemon.control.model import closed_loop

    c = cfg.control
    model = model_from_config(cfg)
    tau_d = time_constant_s(c.derivative_filter_hz)
    tf = closed_loop(
        model,
        float(meta.get("kp", c.kp)),
        float(meta.get("kd", c.kd)),
        tau_d=tau_d,
        feedforward=bool(meta.get("feedforward", c.feedforward)),
        fixed_output=cfg.sim.load != "free",
    )
    _, h = signal.freqresp(tf, w=2.0 * math.pi * np.asarray(freqs, dtype=np.float64))
    return np.asarray(h, dtype=np.complex128)


def frequency_response(run: Run, sp: SegmentSpan, f0: float, f1: float) -> dict[str, Any]:
    """Measured tau_sensor / tau_ref over a chirp segment (H1 estimate, with coherence),
    the analytic closed loop at the same frequencies, and their differences."""
    rows = run.data["profile_cycle"] >= 0
    k, d = _by_cycle(run.data, rows)
    sel = (k >= sp.start) & (k < sp.stop) & np.isfinite(d["tau_sensor"])
    x, y = d["tau_ref"][sel], d["tau_sensor"][sel]
    fs = run.rate_hz
    lo, hi = min(f0, f1), max(f0, f1)
    nperseg = int(min(x.size, 2 ** math.ceil(math.log2(max(16.0, 2.0 * fs / lo)))))
    if nperseg < 16:
        return {}
    x = x - np.mean(x)
    y = y - np.mean(y)
    f, pxx = signal.welch(x, fs, nperseg=nperseg)
    _, pxy = signal.csd(x, y, fs, nperseg=nperseg)
    _, coh = signal.coherence(x, y, fs, nperseg=nperseg)
    band = (f >= lo) & (f <= hi) & (pxx > 0)
    f, h, coh = f[band], pxy[band] / pxx[band], coh[band]
    hm = model_response(run.config, run.meta, f)
    good = coh >= COHERENCE_MIN
    mag_db = 20 * np.log10(np.abs(h))
    model_db = 20 * np.log10(np.abs(hm))
    phase = np.degrees(np.unwrap(np.angle(h)))
    model_phase = np.degrees(np.unwrap(np.angle(hm)))
    diff_db = mag_db - model_db
    out: dict[str, Any] = {
        "f0": f0,
        "f1": f1,
        "resolution_hz": fs / nperseg,
        "points": int(f.size),
        "coherent_points": int(np.count_nonzero(good)),
        "freq_hz": f.tolist(),
        "magnitude_db": mag_db.tolist(),
        "phase_deg": phase.tolist(),
        "coherence": coh.tolist(),
        "model_magnitude_db": model_db.tolist(),
        "model_phase_deg": model_phase.tolist(),
    }
    if np.any(good):
        out["max_abs_diff_db"] = float(np.max(np.abs(diff_db[good])))
        out["rms_diff_db"] = float(np.sqrt(np.mean(diff_db[good] ** 2)))
        out["measured_peak_hz"] = float(f[good][np.argmax(mag_db[good])])
        out["model_peak_hz"] = float(f[np.argmax(model_db)])
        bw = _bandwidth(f, mag_db)
        out["measured_bandwidth_hz"] = bw
        out["model_bandwidth_hz"] = _bandwidth(f, model_db)
    return out


def _bandwidth(f: Array, mag_db: Array) -> float | None:
    """First frequency where the magnitude falls 3 dB below its low-frequency value [Hz]."""
    if f.size < 2:
        return None
    below = np.flatnonzero(mag_db < mag_db[0] - 3.0)
    return float(f[below[0]]) if below.size else None


def compare_loop(
    loop: dict[str, Any], file_overall: dict[str, Any], segs: list[dict[str, Any]]
) -> dict[str, Any]:
    """Largest differences between the loop's own metrics and the file's [N m]."""
    diffs: dict[str, float] = {}

    def d(a: Any, b: Any) -> float | None:
        if a is None or b is None:
            return None
        return abs(float(a) - float(b))

    diffs_rmse = [d(loop.get("rmse_tracking"), file_overall.get("rmse_tracking"))]
    for name, v in (loop.get("rmse_estimate") or {}).items():
        diffs_rmse.append(d(v, file_overall["rmse_estimate"].get(name)))
    sse = []
    for ls, fs in zip(loop.get("segments", []), segs, strict=False):
        if "steady_state_error" in ls:
            sse.append(d(ls["steady_state_error"], fs.get("steady_state_error")))
        diffs_rmse.append(d(ls.get("rmse_tracking"), fs.get("rmse_tracking")))
    vals = [x for x in diffs_rmse if x is not None]
    diffs["max_rmse_diff"] = max(vals) if vals else math.nan
    svals = [x for x in sse if x is not None]
    diffs["max_steady_state_error_diff"] = max(svals) if svals else math.nan
    diffs["samples_loop"] = float(loop.get("samples", 0))
    diffs["samples_file"] = float(file_overall.get("samples", 0))
    return diffs


def analyse(run: Run) -> dict[str, Any]:
    """Every metric of a run, as plain JSON-able values."""
    d = run.data
    rows = _profile_rows(run)
    overall = overall_metrics(d, rows)
    out: dict[str, Any] = {
        "run": str(run.directory),
        "profile": run.meta.get("profile") or None,
        "rate_hz": run.rate_hz,
        "estimator": run.meta.get("estimator"),
        "omega_q_hz": run.meta.get("omega_q_hz"),
        "rows": int(d["t"].size),
        "profile_rows": int(np.count_nonzero(rows)),
        "lost": run.meta.get("lost"),
        "can_frames": run.meta.get("can_frames"),
        "recording_error": run.meta.get("error") or None,
        "trips": sorted({int(x) for x in d["trip"][rows].tolist() if x}) if "trip" in d else [],
        "lateness_us": _percentiles(d.get("lateness_us")),
        "work_us": _percentiles(d.get("work_us")),
        **overall,
    }
    profile = run.profile
    if profile is not None and "profile_cycle" in d:
        spans = profile.spans(run.rate_hz)
        segs = segment_metrics(run, spans)
        out["segments"] = segs
        frfs = []
        for sp in spans:
            seg = profile.segments[sp.index]
            if seg.kind == "chirp":
                frf = frequency_response(run, sp, float(seg.params["f0"]), float(seg.params["f1"]))
                if frf:
                    frf["segment"] = sp.index
                    frfs.append(frf)
        if frfs:
            out["frequency_response"] = frfs
        loop = run.meta.get("loop_metrics")
        if loop:
            out["loop_metrics"] = loop
            out["loop_vs_file"] = compare_loop(loop, overall, segs)
    return out


def _percentiles(x: Array | None) -> dict[str, float] | None:
    if x is None or x.size == 0:
        return None
    q = np.quantile(x, [0.5, 0.99, 0.999])
    return {"p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]), "max": float(np.max(x))}


# -- plots ----------------------------------------------------------------------------------------

PLOT_POINTS_MAX = 20_000


def _estimate_series(
    d: dict[str, Array], rows: npt.NDArray[np.bool_], code: int | None
) -> list[tuple[str, str]]:
    """(column, label in words) of each estimate to draw, bottom to top: the fed-back one last.

    `tau_hat` equals the column of the estimator fed back when one was used throughout (`code`):
    then that column is drawn once, labelled as fed back, instead of two coinciding traces."""
    fed = ESTIMATOR_COLUMNS.get(code) if code is not None else None
    hat = d.get("tau_hat")
    col = d.get(fed) if fed else None
    same = (
        fed in ESTIMATES  # (the torque sensor fed back is drawn as tau_hat, "fed-back estimate")
        and hat is not None
        and col is not None
        and bool(np.allclose(hat[rows], col[rows], rtol=0.0, atol=1e-9, equal_nan=True))
    )
    out: list[tuple[str, str]] = []
    top: list[tuple[str, str]] = []
    for name in ESTIMATES:
        if name == "tau_hat" or name not in d or not np.any(np.isfinite(d[name][rows])):
            continue
        label = ESTIMATE_LABELS.get(name, name)
        if same and name == fed:
            top.append((name, f"{label}, fed back"))
        else:
            out.append((name, label))
    if not same and hat is not None and np.any(np.isfinite(hat[rows])):
        top.append(("tau_hat", "fed-back estimate"))
    return out + top


def timeseries_figure(run: Run, result: dict[str, Any]) -> Any:
    """Reference, torque sensor, fed-back estimate and command over the profile, and the tracking
    error on a scale set by a high percentile of |error| (the steps' spikes clipped, and said so)."""
    d = run.data
    rows = _profile_rows(run)
    t = d["t"][rows] - d["t"][rows][0]
    s = slice(None, None, max(1, t.size // PLOT_POINTS_MAX))
    sensor = d["tau_sensor"][rows]
    word, _ = fed_back(d["estimator"][rows] if "estimator" in d else None, result.get("estimator"))
    fig = new_figure(10, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    # the axis spans what a reader looks for; the command (noisier, larger) is cut at its edges
    lo, hi = signal_limits([d["tau_ref"][rows], sensor, d["tau_hat"][rows]])
    cmd = d["tau_cmd"][rows]
    cut = bool(np.any(np.isfinite(cmd) & ((cmd < lo) | (cmd > hi))))
    ax1.plot(
        t[s],
        cmd[s],
        color=COLORS["tau_cmd"],
        lw=0.5,
        alpha=0.6,
        zorder=ZORDER["tau_cmd"],
        label="command (motor torque, output side)" + ("; cut at the axis" if cut else ""),
    )
    ax1.plot(
        t[s],
        d["tau_ref"][rows][s],
        color=COLORS["tau_ref"],
        lw=1.0,
        ls=(0, (4, 2)),
        zorder=ZORDER["tau_ref"],
        label="reference",
    )
    ax1.plot(
        t[s],
        sensor[s],
        color=COLORS["tau_sensor"],
        lw=1.8,
        zorder=ZORDER["tau_sensor"],
        label="torque sensor",
    )
    ax1.plot(
        t[s],
        d["tau_hat"][rows][s],
        color=COLORS["tau_hat"],
        lw=0.9,
        zorder=ZORDER["tau_hat"],
        label=f"fed-back estimate ({word})",
    )
    ax1.set_ylim(lo, hi)
    ax1.set_ylabel("torque [N m]")
    ax1.legend(fontsize=7, loc="best")
    ax1.grid(True, alpha=0.3)
    error = d["tau_ref"][rows] - sensor
    ax2.plot(t[s], error[s], color=COLORS["tau_sensor"], lw=0.8, label="reference - torque sensor")
    ax2.axhline(0.0, color="k", lw=0.5, zorder=1)
    scale_error_axis(ax2, [error], "tracking error")
    ax2.set_ylabel("reference - sensor [N m]")
    ax2.set_xlabel("time in profile [s]")
    ax2.grid(True, alpha=0.3)
    ax1.set_title(
        f"{result.get('profile') or run.directory.name}: torque tracking with the {word} estimate fed back, "
        f"tracking RMSE {_fmt(result['rmse_tracking'])} N m",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def estimates_figure(run: Run, result: dict[str, Any]) -> Any:
    """Each estimate against the torque sensor (scatter, RMSE in the legend) and its error over
    time, the fed-back estimate drawn on top."""
    d = run.data
    rows = _profile_rows(run)
    t = d["t"][rows] - d["t"][rows][0]
    s = slice(None, None, max(1, t.size // PLOT_POINTS_MAX))
    sensor = d["tau_sensor"][rows]
    word, code = fed_back(d["estimator"][rows] if "estimator" in d else None, result.get("estimator"))
    fig = new_figure(11, 6)
    ax1, ax2 = fig.subplots(1, 2)
    series = _estimate_series(d, rows, code)
    errors = []
    for i, (name, label) in enumerate(series):
        top = i == len(series) - 1
        z = ZORDER["tau_hat"] if top else ZORDER["tau_estimate"] + 0.01 * i
        color = COLORS.get(name, None)
        rm = result["rmse_estimate"].get(name)
        ax1.plot(
            sensor[s],
            d[name][rows][s],
            ".",
            ms=1.5 if top else 1,
            color=color,
            zorder=z,
            label=f"{label} ({_fmt(rm)} N m)",
        )
        err = d[name][rows] - sensor
        errors.append(err)
        ax2.plot(t[s], err[s], lw=0.9 if top else 0.6, color=color, zorder=z, label=label)
    lim = np.nanmax(np.abs(sensor)) if np.any(np.isfinite(sensor)) else 1.0
    ax1.plot([-lim, lim], [-lim, lim], "k", lw=0.8, zorder=1, label="estimate = sensor")
    ax1.set_xlabel("torque sensor [N m]")
    ax1.set_ylabel("estimate [N m]")
    ax1.set_title("estimate against the torque sensor (RMSE in the legend)", fontsize=9)
    scale_error_axis(ax2, errors, "estimate error over time")
    ax2.set_xlabel("time in profile [s]")
    ax2.set_ylabel("estimate - torque sensor [N m]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, markerscale=6)
    fig.suptitle(
        f"{result.get('profile') or run.directory.name}: the force estimates against the torque sensor "
        f"({word} fed back)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def spectra_figure(run: Run, result: dict[str, Any]) -> Any:
    """Welch power spectra of the tracking error and of each estimate's error [(N m)^2/Hz]."""
    d = run.data
    rows = _profile_rows(run)
    sensor = d["tau_sensor"][rows]
    word, code = fed_back(d["estimator"][rows] if "estimator" in d else None, result.get("estimator"))
    fig = new_figure(8, 5)
    ax = fig.subplots()
    ok = np.isfinite(sensor)
    nperseg = min(int(np.count_nonzero(ok)), 4096)
    if nperseg >= 16:
        series = [("tau_ref", "tracking error (reference - torque sensor)", ZORDER["tau_sensor"])]
        est = _estimate_series(d, rows, code)
        series += [
            (
                n,
                f"{label} - torque sensor",
                ZORDER["tau_hat"] if i == len(est) - 1 else ZORDER["tau_estimate"],
            )
            for i, (n, label) in enumerate(est)
        ]
        for name, label, z in series:
            e = (d[name][rows] - sensor)[ok]
            e = e[np.isfinite(e)]
            if e.size >= nperseg:
                f, p = signal.welch(e - np.mean(e), run.rate_hz, nperseg=nperseg)
                color = COLORS["tau_sensor"] if name == "tau_ref" else COLORS.get(name)
                ax.loglog(
                    f[1:],
                    p[1:],
                    lw=1.2 if z >= ZORDER["tau_sensor"] else 0.8,
                    color=color,
                    zorder=z,
                    label=label,
                )
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("power spectral density [(N m)^2/Hz]")
    ax.set_title(
        f"{result.get('profile') or run.directory.name}: spectra of the errors (Welch; {word} fed back)",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_lines():
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def bode_figure(frf: dict[str, Any]) -> Any:
    """Measured closed-loop frequency response of a chirp against the analytic model."""
    fig = new_figure(8, 7)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    f = np.asarray(frf["freq_hz"])
    good = np.asarray(frf["coherence"]) >= COHERENCE_MIN
    mag, ph = np.asarray(frf["magnitude_db"]), np.asarray(frf["phase_deg"])
    ax1.semilogx(f, mag, "-", color="0.75", lw=0.8, label=f"measured, coherence under {COHERENCE_MIN}")
    ax1.semilogx(f[good], mag[good], ".", ms=4, zorder=3, label="measured (cross spectrum / input spectrum)")
    ax1.semilogx(f, frf["model_magnitude_db"], "k", lw=1.2, zorder=2, label="closed-loop model")
    ax1.set_ylabel("|torque sensor / reference| [dB]")
    ax1.legend(fontsize=7)
    ax2.semilogx(f, ph, "-", color="0.75", lw=0.8)
    ax2.semilogx(f[good], ph[good], ".", ms=4, zorder=3)
    ax2.semilogx(f, frf["model_phase_deg"], "k", lw=1.2, zorder=2)
    ax2.set_ylabel("phase [deg]")
    ax3.semilogx(f, frf["coherence"], lw=0.8)
    ax3.axhline(COHERENCE_MIN, color="r", lw=0.6)
    ax3.set_ylabel("coherence")
    ax3.set_xlabel("frequency [Hz]")
    for ax in (ax1, ax2, ax3):
        ax.grid(True, which="both", alpha=0.3)
    ax1.set_title(f"closed-loop frequency response, chirp {frf['f0']:g}-{frf['f1']:g} Hz", fontsize=10)
    fig.tight_layout()
    return fig


def plots(run: Run, result: dict[str, Any], out: Path) -> list[Path]:
    """Write the PNG plots; returns their paths (matplotlib Agg canvas, no global backend)."""
    out.mkdir(parents=True, exist_ok=True)
    written = [
        _save(timeseries_figure(run, result), out / "timeseries.png"),
        _save(estimates_figure(run, result), out / "estimates.png"),
        _save(spectra_figure(run, result), out / "spectra.png"),
    ]
    for frf in result.get("frequency_response", []):
        written.append(_save(bode_figure(frf), out / f"bode-{frf['segment']}.png"))
    return written


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    return path


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


# -- text -----------------------------------------------------------------------------------------


def print_report(result: dict[str, Any], console: Any) -> None:
    """Human-readable tables of `analyse`'s result on a rich console."""
    from rich.table import Table

    console.print(
        f"[bold]{result.get('profile') or 'run'}[/] {result['run']}: {result['profile_rows']} cycles at "
        f"{result['rate_hz']:.0f} Hz, estimator {result.get('estimator')}, lost {result.get('lost')}"
        + (f", [red]{result['recording_error']}[/]" if result.get("recording_error") else "")
    )
    table = Table("RMSE vs torque sensor [N m]", "file", "loop")
    loop = result.get("loop_metrics") or {}
    table.add_row(
        "tracking (ref - sensor)", _fmt(result["rmse_tracking"], 4), _fmt(loop.get("rmse_tracking"), 4)
    )
    for name, v in result["rmse_estimate"].items():
        table.add_row(name, _fmt(v, 4), _fmt((loop.get("rmse_estimate") or {}).get(name), 4))
    console.print(table)
    segs = result.get("segments") or []
    if segs:
        st = Table(
            "seg",
            "kind",
            "start [s]",
            "RMSE [N m]",
            "steady err [N m]",
            "rise [s]",
            "overshoot",
            "settle [s]",
            "gain",
            "phase [deg]",
        )
        for s in segs:
            step = s.get("step") or {}
            label = s["kind"] + (f" {s['frequency']:g} Hz" if s.get("frequency") else "")
            label += f" {s['level']:g} N m" if s.get("level") is not None else ""
            st.add_row(
                f"{s['index']}" + (f".{s['repetition']}" if s["repetition"] else ""),
                label,
                f"{s['start_s']:.2f}",
                _fmt(s["rmse_tracking"]),
                _fmt(s.get("steady_state_error")),
                _fmt(step.get("rise_time_s")),
                f"{step['overshoot_pct']:.1f} %" if "overshoot_pct" in step else "-",
                _fmt(step.get("settling_time_s")),
                _fmt(s.get("gain")),
                _fmt(s.get("phase_deg"), 1),
            )
        console.print(st)
    for frf in result.get("frequency_response", []):
        console.print(
            f"chirp {frf['f0']:g}-{frf['f1']:g} Hz: {frf['coherent_points']}/{frf['points']} points with "
            f"coherence >= {COHERENCE_MIN}; |measured - model| max {_fmt(frf.get('max_abs_diff_db'), 2)} dB, "
            f"rms {_fmt(frf.get('rms_diff_db'), 2)} dB; peak {_fmt(frf.get('measured_peak_hz'), 2)} Hz "
            f"(model {_fmt(frf.get('model_peak_hz'), 2)} Hz), "
            f"-3 dB {_fmt(frf.get('measured_bandwidth_hz'), 2)} Hz "
            f"(model {_fmt(frf.get('model_bandwidth_hz'), 2)} Hz)"
        )
    cmp_ = result.get("loop_vs_file")
    if cmp_:
        console.print(
            f"loop vs file: RMSE differ by at most {cmp_['max_rmse_diff']:.2e} N m, steady-state errors by "
            f"{cmp_['max_steady_state_error_diff']:.2e} N m ({cmp_['samples_loop']:.0f} / "
            f"{cmp_['samples_file']:.0f} samples)"
        )
    lat = result.get("lateness_us")
    if lat:
        console.print(
            f"loop lateness p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us"
        )


def json_safe(value: Any) -> Any:
    """Replace nan/inf by None, recursively (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def report(
    run: str | Path, recording_dir: str | Path = "runs", out: Path | None = None, make_plots: bool = True
) -> dict[str, Any]:
    """Load, analyse, plot (into `out`, default the run folder) and write report.json."""
    r = load_run(find_run(run, recording_dir))
    result: dict[str, Any] = json_safe(analyse(r))
    target = out or r.directory
    if make_plots:
        result["plots"] = [str(p) for p in plots(r, result, target)]
    target.mkdir(parents=True, exist_ok=True)
    (target / "report.json").write_text(json.dumps(result, indent=1))
    return result


__all__ = [
    "STEADY_FRACTION",
    "ReportError",
    "Run",
    "analyse",
    "find_run",
    "frequency_response",
    "load_run",
    "plots",
    "print_report",
    "report",
    "step_response",
]
