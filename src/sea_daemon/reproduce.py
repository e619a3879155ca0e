"""The paper's experiments reproduced through the real engine and the simulated SEA in lockstep.

Every experiment is a torque profile run by :class:`sea_daemon.service.lockstep.Lockstep` (the
daemon's engine, codec and law against the simulated boards, in virtual time); torques are the
bench torque sensor's. Experiments (paper Sec. III-B and V):

1. estimation RMSE of DFM, TFOB (omega_Q 0.1/1/5/10 Hz) and Kalman in a DFM-feedback loop under
   a bank of sines (docs/tfob-notes.md: 0.2/0.5/1 Hz x 2/4/6 Nm). The TFOB at other omega_Q than the
   engine's is recomputed from the run's recorded command, velocity and DFM with the law's own
   filters (:func:`tfob_offline`; the loop does not depend on it because DFM is fed back);
2. the 6 Nm step from 1 s to 6 s: steady-state error (last second) and overshoot;
3. a +0.0005 rad step on the spring measurement, and one on the motor angle, from 1 s to 5 s
   at zero reference, injected in software as the paper did: the output-torque disturbance;
4. tracking RMSE for 3 Nm sines at several frequencies;
5. the paper's tuning curves, the recommended omega_Q and a simulated sweep;
6. the closed-loop frequency response (periodic multisine around 4 Nm, so the torque never
   crosses zero where the DFM offset flips) against the analytic P_cl, continuous and sampled.

Sensor rows lag the reference by one cycle (the SYNC sample of cycle n is logged in cycle n+1):
tracking errors and frequency responses compare ``tau_sensor[n+1]`` with ``tau_ref[n]``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from sea_daemon.assembly import law_params
from sea_daemon.config import Config, load_config
from sea_daemon.control.filters import FirstOrderCoeffs
from sea_daemon.control.law import LawCoeffs, make_law
from sea_daemon.control.loop_analysis import analyze, count_kick, kick_limited_omega_q, loop_model, tf_freq
from sea_daemon.control.model import SeaModel, closed_loop, h_ratio
from sea_daemon.control.tuning import paper_condition_curves, recommend_omega_q
from sea_daemon.paths import DEFAULT_CONFIG
from sea_daemon.profiles import Profile, Segment
from sea_daemon.service.engine import Samples
from sea_daemon.service.lockstep import Lockstep
from sea_daemon.service.telemetry import FIELDS

Array = NDArray[np.float64]
Columns = dict[str, Array]

__all__ = ["Settings", "run", "tfob_offline", "write_report"]

TABLE_OMEGA_Q_HZ = (0.1, 1.0, 5.0, 10.0)


@dataclass(frozen=True)
class Settings:
    """What to run; ``quick()`` is the under-two-minutes variant (shorter runs, fewer sines)."""

    sine_freqs_hz: tuple[float, ...] = (0.2, 0.5, 1.0)
    sine_amps_nm: tuple[float, ...] = (2.0, 4.0, 6.0)
    sine_periods: int = 3
    settle_s: float = 1.0
    tracking_freqs_hz: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0)
    tracking_amp_nm: float = 3.0
    tracking_duration_s: float = 3.0
    sweep_omega_q_hz: tuple[float, ...] = tuple(
        float(x) for x in np.round(np.logspace(-1, np.log10(30), 19), 3)
    )
    frf_freqs_hz: tuple[float, ...] = (
        0.5,
        1.0,
        1.5,
        2.0,
        3.0,
        4.0,
        5.0,
        6.0,
        7.0,
        8.0,
        9.0,
        10.0,
        12.0,
        15.0,
    )
    frf_period_s: float = 2.0
    frf_periods: int = 4
    frf_bias_nm: float = 4.0
    frf_amp_nm: float = 1.5
    spring_step_rad: float = 0.0005
    motor_step_rad: float = 0.0005
    quick: bool = False

    @classmethod
    def quick_settings(cls) -> Settings:
        """Short runs: one period per sine, two tracking frequencies, a coarser sweep."""
        return cls(
            sine_periods=1,
            tracking_freqs_hz=(1.0, 5.0),
            tracking_duration_s=2.0,
            sweep_omega_q_hz=(0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 20.0),
            frf_periods=2,
            quick=True,
        )


# -- running profiles -------------------------------------------------------------------------


def _run(cfg: Config, profile: Profile) -> Columns:
    """One profile through the engine and the simulated SEA (fresh bench each time)."""
    with Lockstep(cfg) as ls:
        ls.bring_up()
        return ls.run_profile(profile)


def _cfg(path: str | None, overrides: dict[str, Any]) -> Config:
    return load_config(path, overrides)


def _est_overrides(name: str, omega_q_hz: float | None = None) -> dict[str, Any]:
    o: dict[str, Any] = {"control.estimator": name}
    if omega_q_hz is not None:
        o["control.omega_q_hz"] = omega_q_hz
    return o


def _seg(kind: str, **p: Any) -> Segment:
    return Segment(kind, p)


def _lfilter(c: FirstOrderCoeffs, x: Array) -> Array:
    b = np.array([c.b0, c.b1])
    a = np.array([1.0, c.a1])
    zi = signal.lfilter_zi(b, a) * x[0]
    y, _ = signal.lfilter(b, a, x, zi=zi)
    return np.asarray(y, dtype=np.float64)


def tfob_offline(coeffs: LawCoeffs, cols: Columns) -> Array:
    """The TFOB the law would compute at ``coeffs``' omega_Q from a run's recorded command,
    velocity and DFM (vectorized; same discretized filters, same command pairing and matched
    velocity low-pass as :func:`sea_daemon.control.law.law_step`)."""
    lag = 1 + coeffs.feedback_delay
    u = np.concatenate([np.full(lag, cols["tau_cmd"][0]), cols["tau_cmd"][:-lag]])
    omega = cols["omega_m"]
    dfm = cols["tau_dfm"]
    lp = coeffs.vel.lp
    if lp is not None:
        u_f, dfm_f = _lfilter(lp, u), _lfilter(lp, dfm)
    else:
        u_f, dfm_f = u, dfm
    q = coeffs.obs.q
    qm = coeffs.obs.qm
    mdob = _lfilter(q, u_f) - _lfilter(qm, omega)
    return mdob + dfm - _lfilter(q, dfm_f)


def _rmse(x: Array) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# -- 1. estimation ----------------------------------------------------------------------------


def _estimation(path: str | None, st: Settings) -> dict[str, Any]:
    cfg = _cfg(path, _est_overrides("dfm"))
    base = law_params(cfg)
    runs: list[Columns] = []
    masks: list[NDArray[np.bool_]] = []
    lead = 0.5
    for f in st.sine_freqs_hz:
        for a in st.sine_amps_nm:
            dur = st.settle_s + st.sine_periods / f
            prof = Profile(
                f"sine{a:g}nm{f:g}hz",
                "",
                (
                    _seg("hold", duration=lead, value=0.0),
                    _seg("sine", duration=dur, amplitude=a, frequency=f),
                ),
            )
            cols = _run(cfg, prof)
            t = cols["t"] - cols["t"][0]
            runs.append(cols)
            masks.append(t >= lead + st.settle_s)
    sensor = np.concatenate([c["tau_sensor"][m] for c, m in zip(runs, masks, strict=True)])

    def err(get: Callable[[Columns], Array]) -> float:
        return _rmse(np.concatenate([get(c)[m] for c, m in zip(runs, masks, strict=True)]) - sensor)

    sweep: dict[str, float] = {}
    for wq in sorted(set(st.sweep_omega_q_hz) | set(TABLE_OMEGA_Q_HZ)):
        coeffs = make_law(dataclasses.replace(base, omega_q=2.0 * math.pi * wq))
        sweep[f"{wq:g}"] = err(lambda c, k=coeffs: tfob_offline(k, c))  # type: ignore[misc]
    best = min(sweep, key=lambda k: sweep[k])
    return {
        "dfm": err(lambda c: c["tau_dfm"]),
        "tfob": {f"{w:g}": sweep[f"{w:g}"] for w in TABLE_OMEGA_Q_HZ},
        "kalman": err(lambda c: c["tau_kalman"]),
        "sweep": sweep,
        "sweep_best_omega_q": float(best),
        "sweep_best_rmse": sweep[best],
        "samples": int(sensor.size),
        "_example": runs[len(runs) // 2],
        "_example_mask": masks[len(runs) // 2],
    }


# -- 2. step ----------------------------------------------------------------------------------


STEP_PROFILE = Profile(
    "step6nm",
    "6 N m from 1 s to 6 s",
    (
        _seg("hold", duration=1.0, value=0.0),
        _seg("step", duration=5.0, value=6.0),
        _seg("hold", duration=2.0, value=0.0),
    ),
)


def step_metrics(cols: Columns, level: float = 6.0) -> dict[str, float]:
    """Steady-state error (mean of the step's last second) and overshoot [Nm], sensor torque."""
    idx = np.flatnonzero(cols["tau_ref"] == level)
    start, end = int(idx[0]), int(idx[-1]) + 1
    sensor = cols["tau_sensor"]
    last = slice(max(start, end - 1000), end + 1)
    return {
        "steady_state_error": float(level - np.mean(sensor[last.start + 1 : last.stop])),
        "overshoot": float(max(0.0, np.max(sensor[start + 1 : end + 1]) - level)),
        "trips": float(np.count_nonzero(cols["trip"])),
    }


def _variants() -> list[tuple[str, dict[str, Any]]]:
    out = [("dfm", _est_overrides("dfm"))]
    out += [(f"tfob {w:g}", _est_overrides("tfob", w)) for w in TABLE_OMEGA_Q_HZ]
    out.append(("kalman", _est_overrides("kalman")))
    return out


def _steps(path: str | None) -> tuple[dict[str, Any], dict[str, Columns]]:
    res: dict[str, Any] = {"tfob": {}}
    traces: dict[str, Columns] = {}
    for name, over in _variants():
        cols = _run(_cfg(path, over), STEP_PROFILE)
        traces[name] = cols
        m = step_metrics(cols)
        if name.startswith("tfob"):
            res["tfob"][name.split()[1]] = m
        else:
            res[name] = m
    return res, traces


# -- 3. measurement steps ---------------------------------------------------------------------


def _meas_steps(path: str | None, st: Settings) -> tuple[dict[str, Any], dict[str, dict[str, Columns]]]:
    res: dict[str, Any] = {}
    traces: dict[str, dict[str, Columns]] = {}
    for channel, size in (("theta_s", st.spring_step_rad), ("theta_m", st.motor_step_rad)):
        prof = Profile(
            f"{channel}-step",
            f"{size} rad on {channel} from 1 s to 5 s, zero reference",
            (_seg("hold", duration=7.0, value=0.0),),
            inject={channel: (_seg("hold", duration=1.0, value=0.0), _seg("hold", duration=4.0, value=size))},
        )
        res[channel] = {"step_rad": size}
        traces[channel] = {}
        for name, over in _variants():
            cols = _run(_cfg(path, over), prof)
            t = cols["t"] - cols["t"][0]
            win = (t >= 1.0) & (t < 6.0)
            tau = cols["tau_sensor"][win]
            res[channel][name] = {
                "rmse": _rmse(tau),
                "peak": float(np.max(np.abs(tau))),
                "mean_last_s_of_step": float(np.mean(cols["tau_sensor"][(t >= 4.0) & (t < 5.0)])),
            }
            traces[channel][name] = cols
    return res, traces


# -- 4. tracking ------------------------------------------------------------------------------


def _tracking(path: str | None, st: Settings) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for name, over in _variants():
        cfg = _cfg(path, over)
        row: dict[str, dict[str, float]] = {}
        for f in st.tracking_freqs_hz:
            dur = max(st.tracking_duration_s, 0.5 + 2.0 / f)
            prof = Profile(
                "track", "", (_seg("sine", duration=dur, amplitude=st.tracking_amp_nm, frequency=f),)
            )
            cols = _run(cfg, prof)
            t = cols["t"] - cols["t"][0]
            m = (t >= dur - max(1.0, 1.0 / f))[:-1]
            ref = cols["tau_ref"][:-1][m]
            out = cols["tau_sensor"][1:][m]
            row[f"{f:g}"] = {
                "tracking_rmse": _rmse(out - ref),
                "estimation_rmse": _rmse(cols["tau_hat"][1:][m] - out),
            }
        res[name] = row
    return res


# -- 6. closed-loop frequency response ---------------------------------------------------------


def _multisine(freqs: Sequence[float], period: float, rate: float) -> Array:
    n = int(round(period * rate))
    t = np.arange(n) / rate
    k = np.arange(1, len(freqs) + 1)
    phases = -math.pi * k * (k - 1) / len(freqs)  # Schroeder: low crest factor
    wave = sum(np.sin(2.0 * math.pi * f * t + p) for f, p in zip(freqs, phases, strict=True))
    w = np.asarray(wave, dtype=np.float64)
    return w / float(np.max(np.abs(w)))


def _frf(path: str | None, st: Settings) -> dict[str, Any]:
    freqs = [f for f in st.frf_freqs_hz if abs(f * st.frf_period_s - round(f * st.frf_period_s)) < 1e-9]
    cfg0 = _cfg(path, _est_overrides("dfm"))
    rate = cfg0.loop.rate_hz
    period = _multisine(freqs, st.frf_period_s, rate)
    n_per = period.size
    lead = 1.0
    ref = np.concatenate(
        [
            np.full(int(lead * rate), st.frf_bias_nm),
            np.tile(st.frf_bias_nm + st.frf_amp_nm * period, st.frf_periods + 1),
        ]
    )
    measured: dict[str, NDArray[np.complex128]] = {}
    for name, over in (("dfm", _est_overrides("dfm")), ("tfob", _est_overrides("tfob"))):
        cfg = _cfg(path, over)
        with Lockstep(cfg) as ls:
            ls.bring_up()
            cursor = ls.engine.telemetry.cursor(from_now=True)
            ls.engine.do_run_profile("frf", Samples([float(v) for v in ref]))(ls.now)
            ls.tick(ref.size + 4)
            rows = cursor.read()
        data = np.array(rows, dtype=float)
        col = {k: data[:, i] for i, k in enumerate(FIELDS)}
        pc = col["profile_cycle"].astype(int)
        first = int(np.flatnonzero(pc == ref.size - st.frf_periods * n_per)[0])
        r = col["tau_ref"][first : first + st.frf_periods * n_per]
        y = col["tau_sensor"][first + 1 : first + 1 + st.frf_periods * n_per]
        bins = [int(round(f * st.frf_period_s * st.frf_periods)) for f in freqs]
        R = np.fft.rfft(r - r.mean())[bins]
        Y = np.fft.rfft(y - y.mean())[bins]
        measured[name] = np.asarray(Y / R, dtype=np.complex128)
    f_arr = np.array(freqs)
    base = law_params(cfg0)
    model: SeaModel = base.model
    pd = base.pd
    cont = closed_loop(model, pd.kp, pd.kd, tau_d=pd.tau_d, feedforward=pd.feedforward)
    _, h_cont = signal.freqresp(cont, 2.0 * math.pi * f_arr)
    coeffs = make_law(base)
    lm = loop_model(coeffs)
    h_samp = tf_freq(lm.ref_to_torque, f_arr, base.dt)
    # the sampled analytic model's r -> tau(t_n) includes the loop's own measurement delay;
    # we compare tau(t_n) = sensor[n+1] with r[n], so both are on the same instants
    to10 = f_arr <= 10.0 + 1e-9
    hd, ht = measured["dfm"], measured["tfob"]
    rel_cont = np.abs(np.abs(hd) - np.abs(h_cont)) / np.abs(h_cont)
    rel_samp = np.abs(np.abs(hd) - np.abs(h_samp)) / np.abs(h_samp)
    rel_tfob_cont = np.abs(np.abs(ht) - np.abs(h_cont)) / np.abs(h_cont)
    diff = np.abs(np.abs(ht) - np.abs(hd)) / np.abs(hd)
    return {
        "freqs_hz": freqs,
        "max_rel_error_to_10hz": float(np.max(rel_cont[to10])),
        "max_rel_error_to_10hz_sampled_model": float(np.max(rel_samp[to10])),
        "max_rel_error_to_10hz_tfob": float(np.max(rel_tfob_cont[to10])),
        "tfob_vs_dfm_max_rel_diff": float(np.max(diff[to10])),
        "tfob_vs_dfm_max_complex_diff": float(np.max(np.abs(ht - hd)[to10] / np.abs(hd[to10]))),
        "_mag": {
            "dfm": np.abs(hd).tolist(),
            "tfob": np.abs(ht).tolist(),
            "continuous": np.abs(h_cont).tolist(),
            "sampled": np.abs(h_samp).tolist(),
        },
        "_phase_deg": {
            "dfm": np.degrees(np.angle(hd)).tolist(),
            "tfob": np.degrees(np.angle(ht)).tolist(),
            "continuous": np.degrees(np.angle(h_cont)).tolist(),
            "sampled": np.degrees(np.angle(h_samp)).tolist(),
        },
    }


# -- 5. tuning --------------------------------------------------------------------------------


def _tuning(path: str | None, st: Settings) -> dict[str, Any]:
    cfg = _cfg(path, {})
    base = law_params(cfg)
    a = cfg.actuator
    H = h_ratio(a.motor_encoder_counts_per_turn, a.gear_ratio, a.spring_encoder_bits)
    rec = recommend_omega_q(
        base.model,
        dt=base.dt,
        motor_counts_per_turn=a.motor_encoder_counts_per_turn,
        spring_bits=a.spring_encoder_bits,
        offset_nm=cfg.sim.mech_offset,
        offset_width_nm=cfg.sim.mech_offset_width,
        ref_freqs_hz=st.sine_freqs_hz,
        ref_amps_nm=st.sine_amps_nm,
        velocity_tau=base.velocity_tau,
    )
    grid = 2.0 * math.pi * np.logspace(-1, 2, 61)
    curves = [
        paper_condition_curves(base.model, grid, H=h, kp=base.pd.kp, kd=base.pd.kd, dt=base.dt, w=None)
        for h in (0.5, H, 8.0, 128.0, 2048.0)
    ]
    loops = {}
    for w in sorted((*TABLE_OMEGA_Q_HZ, 2.0)):
        c = make_law(dataclasses.replace(base, omega_q=2.0 * math.pi * w))
        r = analyze(c)
        raw = make_law(dataclasses.replace(base, omega_q=2.0 * math.pi * w, velocity_tau=0.0))
        loops[f"{w:g}"] = {
            "phase_margin_deg": r.phase_margin,
            "gain_margin": r.gain_margin,
            "count_kick_nm": count_kick(c),
            "count_kick_unfiltered_nm": count_kick(raw),
        }
    return {
        "H": H,
        "recommended_omega_q": rec.omega_q_hz,
        "predicted_rmse_at_recommended": float(np.min(rec.rmse)),
        "predicted_dfm_rmse": rec.dfm_rmse,
        "_rec": rec,
        "_curves": curves,
        "loops": loops,
        "slew_step_nm": base.slew_rate * base.dt,
        "omega_q_loop_limit": kick_limited_omega_q(make_law(base)) / (2.0 * math.pi),
    }


# -- all ---------------------------------------------------------------------------------------


@dataclass
class Results:
    """Everything one reproduction produced: the JSON-able numbers and the traces to plot."""

    numbers: dict[str, Any]
    traces: dict[str, Any] = field(default_factory=dict)


def run(
    config_path: str | None = None, settings: Settings | None = None, log: Callable[[str], None] = print
) -> Results:
    """Run every experiment; returns numbers (the JSON) and traces (for the figures)."""
    st = settings or Settings()
    t0 = time.perf_counter()
    log("estimation bank ...")
    est = _estimation(config_path, st)
    log(f"  {time.perf_counter() - t0:.1f} s; 6 Nm steps ...")
    steps, step_traces = _steps(config_path)
    log(f"  {time.perf_counter() - t0:.1f} s; measurement steps ...")
    msteps, mtraces = _meas_steps(config_path, st)
    log(f"  {time.perf_counter() - t0:.1f} s; tracking ...")
    track = _tracking(config_path, st)
    log(f"  {time.perf_counter() - t0:.1f} s; closed-loop FRF ...")
    frf = _frf(config_path, st)
    log(f"  {time.perf_counter() - t0:.1f} s; tuning ...")
    tune = _tuning(config_path, st)
    cfg = _cfg(config_path, {})
    rec = tune["recommended_omega_q"]
    sweep = est["sweep"]
    rec_key = min(sweep, key=lambda k: abs(math.log(float(k) / rec)))
    numbers: dict[str, Any] = {
        "estimation_rmse": {k: est[k] for k in ("dfm", "tfob", "kalman")},
        "step": steps,
        "closed_loop_fit": {k: v for k, v in frf.items() if not k.startswith("_")},
        "recommended_omega_q": rec,
        "H": tune["H"],
        "sweep": {
            "omega_q_hz_to_rmse": sweep,
            "best_omega_q": est["sweep_best_omega_q"],
            "best_rmse": est["sweep_best_rmse"],
            "rmse_at_recommended": sweep[rec_key],
            "recommended_grid_point": float(rec_key),
        },
        "measurement_steps": msteps,
        "tracking": track,
        "loop": {
            "slew_step_nm": tune["slew_step_nm"],
            "omega_q_loop_limit_hz": tune["omega_q_loop_limit"],
            "by_omega_q": tune["loops"],
        },
        "settings": {
            **{k: v for k, v in dataclasses.asdict(st).items()},
            "config": config_path,
            "omega_q_hz_default": cfg.control.omega_q_hz,
            "velocity_filter_hz": cfg.control.velocity_filter_hz,
            "rate_hz": cfg.loop.rate_hz,
            "mech_offset_nm": cfg.sim.mech_offset,
            "mech_offset_width_nm": cfg.sim.mech_offset_width,
        },
        "wall_s": time.perf_counter() - t0,
    }
    traces = {
        "estimation": (est["_example"], est["_example_mask"]),
        "steps": step_traces,
        "meas": mtraces,
        "frf": frf,
        "rec": tune["_rec"],
        "curves": tune["_curves"],
    }
    return Results(numbers, traces)


# -- report ------------------------------------------------------------------------------------


def _fig(path: Path, draw: Callable[[Any], None], size: tuple[float, float] = (8.0, 4.0)) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    draw(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path.name


def _figures(res: Results, out: Path) -> dict[str, str]:
    tr = res.traces
    names: dict[str, str] = {}
    n = res.numbers

    def est_bars(fig: Any) -> None:
        ax = fig.subplots()
        sweep = n["sweep"]["omega_q_hz_to_rmse"]
        f = np.array([float(k) for k in sweep])
        o = np.argsort(f)
        ax.semilogx(f[o], np.array(list(sweep.values()))[o], "bo-", label="TFOB (simulated sweep)")
        ax.axhline(n["estimation_rmse"]["dfm"], color="r", label="DFM")
        ax.axhline(n["estimation_rmse"]["kalman"], color="g", label="Kalman")
        rec = tr["rec"]
        ax.semilogx(rec.omega_q_grid / (2 * math.pi), rec.rmse, "b:", label="TFOB predicted (analytic)")
        ax.axvline(
            n["recommended_omega_q"],
            color="k",
            ls=":",
            label=f"recommended {n['recommended_omega_q']:.2f} Hz",
        )
        ax.set_xlabel("omega_Q [Hz]")
        ax.set_ylabel("estimation RMSE [Nm]")
        ax.set_ylim(0, max(1.2, n["estimation_rmse"]["dfm"] * 1.2))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)

    names["estimation"] = _fig(out / "estimation_rmse.png", est_bars)

    def est_trace(fig: Any) -> None:
        cols, _ = tr["estimation"]
        ax = fig.subplots()
        t = cols["t"] - cols["t"][0]
        ax.plot(t, cols["tau_sensor"], "k", lw=1, label="torque sensor")
        ax.plot(t, cols["tau_dfm"], "r", lw=0.8, label="DFM")
        ax.plot(t, cols["tau_tfob"], "b", lw=0.8, label="TFOB (engine's omega_Q)")
        ax.plot(t, cols["tau_kalman"], "g", lw=0.8, label="Kalman")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("torque [Nm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)

    names["estimation_trace"] = _fig(out / "estimation_trace.png", est_trace)

    def steps(fig: Any) -> None:
        ax = fig.subplots()
        for name, cols in tr["steps"].items():
            ax.plot(cols["t"] - cols["t"][0], cols["tau_sensor"], lw=0.9, label=name.upper())
        first = next(iter(tr["steps"].values()))
        ax.plot(first["t"] - first["t"][0], first["tau_ref"], "k--", lw=1, label="reference")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("output torque (sensor) [Nm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)

    names["step"] = _fig(out / "step6nm.png", steps)

    def meas(fig: Any) -> None:
        axs = fig.subplots(1, 2)
        for ax, (channel, runs) in zip(axs, tr["meas"].items(), strict=True):
            for name, cols in runs.items():
                ax.plot(cols["t"] - cols["t"][0], cols["tau_sensor"], lw=0.8, label=name.upper())
            ax.set_title(f"+{n['measurement_steps'][channel]['step_rad']} rad on {channel}, 1-5 s")
            ax.set_xlabel("time [s]")
            ax.set_ylabel("output torque [Nm]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6)

    names["meas"] = _fig(out / "measurement_steps.png", meas, (11.0, 4.0))

    def frf(fig: Any) -> None:
        d = tr["frf"]
        f = np.array(d["freqs_hz"])
        ax1, ax2 = fig.subplots(2, 1, sharex=True)
        for key, style in (("continuous", "k-"), ("sampled", "k:"), ("dfm", "ro"), ("tfob", "bx")):
            ax1.plot(f, d["_mag"][key], style, label=key)
            ax2.plot(f, d["_phase_deg"][key], style, label=key)
        ax1.set_ylabel("|tau_s / tau_ref|")
        ax2.set_ylabel("phase [deg]")
        ax2.set_xlabel("frequency [Hz]")
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)
        ax1.legend(fontsize=7)

    names["frf"] = _fig(out / "closed_loop_frf.png", frf, (7.0, 6.0))

    from sea_daemon.tuning_plots import plot_paper_curves, plot_recommendation

    plot_paper_curves(tr["curves"], out / "paper_tuning_curves.png")
    names["curves"] = "paper_tuning_curves.png"
    plot_recommendation(tr["rec"], out / "recommendation.png")
    names["recommendation"] = "recommendation.png"
    return names


def _f(x: float, d: int = 3) -> str:
    return f"{x:.{d}f}"


def write_report(res: Results, out: Path, command: str) -> Path:
    """Write REPORT.md and its PNGs into ``out``; returns the report's path."""
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(res, out)
    n = res.numbers
    s = n["settings"]
    e = n["estimation_rmse"]
    L: list[str] = []
    w = L.append
    w("# The paper reproduced on the simulated SEA\n")
    w(
        f"Generated by `{command}` ({'quick' if s['quick'] else 'full'} settings, {n['wall_s']:.0f} s wall). "
        "Every run goes through the daemon's engine, codec and control law against the simulated "
        "boards in lockstep (virtual time); torques are the bench torque sensor's. "
        f"Loop {s['rate_hz']:g} Hz, paper's Table parameters (the shipped `cpea.yaml`), DFM mechanical "
        f"offset +-{s['mech_offset_nm']:g} Nm flipping over {s['mech_offset_width_nm']:g} Nm, "
        f"H = {n['H']:.3f}, velocity low-pass {s['velocity_filter_hz']:g} Hz (matched, see below).\n"
    )
    w("## 1. Estimation RMSE (paper Table II)\n")
    freqs = "/".join(f"{x:g}" for x in s["sine_freqs_hz"])
    amps = "/".join(f"{x:g}" for x in s["sine_amps_nm"])
    w(
        f"DFM-feedback loop (PD + feed-forward), {len(s['sine_freqs_hz']) * len(s['sine_amps_nm'])} "
        f"sines {freqs} Hz x {amps} Nm, each {s['settle_s']:g} s settling then {s['sine_periods']} "
        "period(s) scored. TFOB at each omega_Q from the same runs with the law's filters.\n"
    )
    w("| estimation RMSE [Nm] | DFM | TFOB 0.1 Hz | 1 Hz | 5 Hz | 10 Hz | Kalman |")
    w("|---|---|---|---|---|---|---|")
    w("| paper (hardware) | 0.77 to 0.82 | 0.678 | 0.311 | 0.298 | 0.403 | - |")
    t = e["tfob"]
    w(
        f"| this simulation | {_f(e['dfm'])} | {_f(t['0.1'])} | {_f(t['1'])} | {_f(t['5'])} "
        f"| {_f(t['10'])} | {_f(e['kalman'])} |\n"
    )
    sw = n["sweep"]
    w(
        f"Simulated sweep: best TFOB {_f(sw['best_rmse'])} Nm at omega_Q = {sw['best_omega_q']:g} Hz "
        f"({_f(sw['best_rmse'] / e['dfm'], 2)} of DFM). Recommended omega_Q (analytic, "
        f"`tuning.recommend_omega_q`): {n['recommended_omega_q']:.2f} Hz; simulated RMSE at the "
        f"nearest sweep point ({sw['recommended_grid_point']:g} Hz): {_f(sw['rmse_at_recommended'])} Nm.\n"
    )
    w(f"![estimation RMSE vs omega_Q]({figs['estimation']})\n")
    w(f"![estimates during one sine]({figs['estimation_trace']})\n")
    w("## 2. 6 Nm step, 1 s to 6 s (paper Fig. time)\n")
    w("| feedback | steady-state error [Nm] | overshoot [Nm] |")
    w("|---|---|---|")
    st_ = n["step"]
    w(f"| DFM | {_f(st_['dfm']['steady_state_error'])} | {_f(st_['dfm']['overshoot'])} |")
    for k, v in st_["tfob"].items():
        w(f"| TFOB {k} Hz | {_f(v['steady_state_error'])} | {_f(v['overshoot'])} |")
    w(f"| Kalman | {_f(st_['kalman']['steady_state_error'])} | {_f(st_['kalman']['overshoot'])} |\n")
    w(
        "Steady-state error: mean over the step's last second. The overshoot is the paper's PD with "
        "feed-forward itself (the linear sampled model overshoots a 6 Nm step by more; the slew and "
        "torque limits cut the first kick).\n"
    )
    w(f"![6 Nm step]({figs['step']})\n")
    w("## 3. Measurement steps (paper Fig. noise_s, noise_m)\n")
    ms = n["measurement_steps"]
    w(
        f"Zero reference; +{ms['theta_s']['step_rad']} rad added to the spring measurement, or "
        f"+{ms['theta_m']['step_rad']} rad (output side, "
        f"{ms['theta_m']['step_rad'] * 100:g} rad at the motor) "
        "to the motor angle, from 1 s to 5 s, in the controller's software as in the paper. Output "
        "torque over 1 s to 6 s:\n"
    )
    w("| feedback | theta_s step: RMSE [Nm] | peak | mean 4-5 s | theta_m step: RMSE [Nm] | peak |")
    w("|---|---|---|---|---|---|")
    for name in ms["theta_s"]:
        if name == "step_rad":
            continue
        a_, b_ = ms["theta_s"][name], ms["theta_m"][name]
        w(
            f"| {name.upper()} | {_f(a_['rmse'])} | {_f(a_['peak'])} | {_f(a_['mean_last_s_of_step'])} "
            f"| {_f(b_['rmse'])} | {_f(b_['peak'])} |"
        )
    w("")
    w(f"![measurement steps]({figs['meas']})\n")
    w("## 4. Tracking, 3 Nm sines (paper Fig. freq_r)\n")
    tr_ = n["tracking"]
    fl = list(next(iter(tr_.values())).keys())
    w("| tracking RMSE [Nm] | " + " | ".join(f"{x} Hz" for x in fl) + " |")
    w("|---|" + "---|" * len(fl))
    for name, row in tr_.items():
        w(f"| {name.upper()} | " + " | ".join(_f(row[x]["tracking_rmse"]) for x in fl) + " |")
    w("\nEstimation RMSE of the fed-back estimate during the same runs:\n")
    w("| estimation RMSE [Nm] | " + " | ".join(f"{x} Hz" for x in fl) + " |")
    w("|---|" + "---|" * len(fl))
    for name, row in tr_.items():
        w(f"| {name.upper()} | " + " | ".join(_f(row[x]["estimation_rmse"]) for x in fl) + " |")
    w("")
    w("## 5. Tuning\n")
    w(
        f"H = {n['H']:.3f} (spring-encoder counts per turn over the output-side motor counts: "
        "the paper's 2.621 needs 2000 counts per motor turn, i.e. no x4 decoding). The paper's "
        "infinity-norm curves (left: eq. opt; right: the simplified form) have no interior optimum "
        "for any H (docs/tfob-notes.md, pitfall 4); the recommendation minimizes the predicted estimation "
        "error instead.\n"
    )
    w(f"![paper curves]({figs['curves']})\n")
    w(f"![recommendation]({figs['recommendation']})\n")
    w("## 6. Closed-loop frequency response\n")
    c = n["closed_loop_fit"]
    w(
        f"Periodic Schroeder multisine ({', '.join(f'{x:g}' for x in c['freqs_hz'])} Hz), "
        f"{s['frf_amp_nm']:g} Nm peak around {s['frf_bias_nm']:g} Nm, {s['frf_periods']} periods of "
        f"{s['frf_period_s']:g} s after one settling period; response = DFT(sensor[n+1]) / DFT(ref[n]).\n"
    )
    w("| quantity | value |")
    w("|---|---|")
    w(
        "| max magnitude error, DFM loop vs continuous P_cl (with FF), to 10 Hz "
        f"| {100 * c['max_rel_error_to_10hz']:.2f} % |"
    )
    w(
        "| same vs the sampled model (ZOH, one-cycle measurement delay) "
        f"| {100 * c['max_rel_error_to_10hz_sampled_model']:.2f} % |"
    )
    w(f"| TFOB loop vs continuous P_cl | {100 * c['max_rel_error_to_10hz_tfob']:.2f} % |")
    w(f"| TFOB vs DFM, magnitude | {100 * c['tfob_vs_dfm_max_rel_diff']:.2f} % |")
    w(f"| TFOB vs DFM, complex | {100 * c['tfob_vs_dfm_max_complex_diff']:.2f} % |\n")
    w(f"![closed-loop FRF]({figs['frf']})\n")
    w("## 7. Loop margins and the TFOB-PD oscillation\n")
    lp = n["loop"]
    w(
        f"Sampled loop of the engine (`control.loop_analysis`), fixed output, TFOB feedback; slew "
        f"step {lp['slew_step_nm']:g} Nm per cycle; largest omega_Q whose count kick stays below "
        f"it: {lp['omega_q_loop_limit_hz']:.2f} Hz:\n"
    )
    w(
        "| omega_Q [Hz] | phase margin [deg] | gain margin | kick of one encoder count [Nm] "
        "| same, unfiltered velocity |"
    )
    w("|---|---|---|---|---|")
    for k, v in lp["by_omega_q"].items():
        w(
            f"| {k} | {v['phase_margin_deg']:.1f} | {v['gain_margin']:.2f} | {v['count_kick_nm']:.2f} "
            f"| {v['count_kick_unfiltered_nm']:.2f} |"
        )
    w("")
    w(OSCILLATION_NOTE)
    path = out / "REPORT.md"
    path.write_text("\n".join(L) + "\n")
    return path


OSCILLATION_NOTE = """\
Why TFOB-PD at omega_Q = 5 Hz oscillated holding 2 Nm (fixed now), in short:

* The linear loop is stable with the paper's gains at every omega_Q (table above: the margins
  equal the DFM loop's once the observer pairs each sample with the command that produced it).
* Each motor-encoder count (3.1e-5 rad output side, 0.155 Nm of spring torque) makes the raw
  backward-difference velocity jump by q/dt = 0.031 rad/s for one cycle; Q(J s + B) passes it
  with gain J omega_Q (0.6 Nm at 5 Hz) and the PD's Kd/dt = 14 turns it into command steps of
  +9, -17, +9 Nm: far above the 4000 Nm/s slew limit (4 Nm per cycle).
* The limiter clips the return more than the rise (up +4, back only to the start), so every
  count leaves a net impulse of about 3.4 Nm ms in the direction the motor moved: a negative
  damping of 3.4e-3/3.1e-5 = 108 Nm s/rad against the 70 Nm s/rad of Kd K_s + B. The oscillation
  grows until the counts come every other cycle, i.e. about 0.6 Nm of torque at the ~20 Hz
  closed-loop resonance: the measured std was 0.4 to 0.6 Nm, the command alternating by 4 Nm.
  At 1 Hz the kick (3.6 Nm) stays under the slew step: no oscillation, as observed. Without a
  slew limit there is none either; at zero torque the motor stands still and no count changes.
* Fix, in the estimator: the motor velocity is low-passed (`control.velocity_filter_hz`, default
  100 Hz, five times the closed-loop resonance) and the SAME filter F is applied to the motor
  torque and to the DFM inside the TFOB, so Q becomes Q F in both halves: the estimate stays
  unbiased and complementary and the loop margins stay those of the DFM loop. The kick of one
  count drops by 6.4x: below the slew step up to omega_Q = 7.0 Hz (`kick_limited_omega_q`;
  1.1 Hz unfiltered). The default omega_Q stays 5 Hz; above the limit (e.g. 10 Hz) a small
  limit cycle (0.06 Nm std holding 2 Nm) remains. A filter on omega alone (the old option)
  biases the mDOB and costs gain margin (1.5 at omega_Q = 10 Hz).
* Second finding: the observers paired a sample taken at the SYNC of cycle n-1 with the command
  sent in cycle n-1, which was not yet acting when the sample was taken. That puts Q (1 - z^-1) u
  into the estimate and halves the gain margin at 5 Hz (3.3 vs 6.8; 1.6 at 10 Hz). The law now
  pairs the samples with the command held while they were taken (`LawParams.feedback_delay`).
"""


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: run everything, write the report (and JSON); exit 0 when every run had no trip."""
    import argparse

    ap = argparse.ArgumentParser(prog="reproduce_paper", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs, fewer sines (under 2 minutes)")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), help="configuration (default: the paper's cPEA)")
    ap.add_argument("--out", default="docs/reproduce", help="report directory")
    ap.add_argument("--json", default=None, help="also write the numbers as JSON here")
    args = ap.parse_args(list(argv) if argv is not None else None)
    config = args.config if Path(args.config).exists() else None
    st = Settings.quick_settings() if args.quick else Settings()
    res = run(config, st, log=lambda m: print(m, flush=True))
    cmd = "tools/reproduce_paper.py" + (" --quick" if args.quick else "")
    report = write_report(res, Path(args.out), cmd)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(_jsonable(res.numbers), indent=2))
    n = res.numbers
    e = n["estimation_rmse"]
    print(f"report: {report}")
    print(
        f"estimation RMSE [Nm]: DFM {e['dfm']:.3f}, TFOB "
        + ", ".join(f"{k} Hz {v:.3f}" for k, v in e["tfob"].items())
        + f", Kalman {e['kalman']:.3f}; recommended omega_Q {n['recommended_omega_q']:.2f} Hz; "
        f"wall {n['wall_s']:.0f} s"
    )
    trips = [
        v.get("trips", 0.0) for v in [n["step"]["dfm"], n["step"]["kalman"], *n["step"]["tfob"].values()]
    ]
    return 0 if not any(trips) else 1
