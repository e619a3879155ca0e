"""`sea demo`: the daemon's engine with TFOB-PD and with DFM-PD on the simulated SEA, compared.

Runs the paper's 6 N m step (1 s to 6 s) in lockstep (the real engine, the real codec, the
simulated boards over a python-can bus) once per estimator, then prints the steady-state
error, overshoot and RMS errors against the bench torque sensor, and writes a plot and JSON.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from sea_daemon.config import load_config
from sea_daemon.paths import DEFAULT_CONFIG, PROFILES
from sea_daemon.profiles import Profile, Segment, load_profile
from sea_daemon.service.lockstep import Lockstep

STEP_PROFILE = PROFILES / "step6nm.yaml"


def _profile(quick: bool) -> Profile:
    if STEP_PROFILE.exists() and not quick:
        return load_profile(STEP_PROFILE)
    hold, step = (0.3, 2.0) if quick else (1.0, 5.0)
    return Profile(
        "step6nm" + ("-quick" if quick else ""),
        "6 N m step",
        (
            Segment("hold", {"duration": hold, "value": 0.0}),
            Segment("step", {"duration": step, "value": 6.0}),
            Segment("hold", {"duration": 1.0, "value": 0.0}),
        ),
    )


def step_metrics(cols: dict[str, np.ndarray[Any, Any]], level: float = 6.0) -> dict[str, float]:
    """Steady-state error (last second of the step), overshoot and RMS errors [N m]."""
    on = cols["tau_ref"] == level
    idx = np.flatnonzero(on)
    if idx.size == 0:
        raise ValueError("the step never reached its level")
    start, end = idx[0], idx[-1] + 1
    rate = 1.0 / float(np.median(np.diff(cols["t"])))
    last = slice(max(start, end - int(rate)), end)
    sensor = cols["tau_sensor"]
    during = slice(start, end)
    return {
        "steady_state_error": float(level - np.mean(sensor[last])),
        "overshoot": float(max(0.0, np.max(sensor[during]) - level)),
        "tracking_rmse": float(np.sqrt(np.mean((cols["tau_ref"] - sensor) ** 2))),
        "estimate_rmse": float(np.sqrt(np.mean((cols["tau_hat"] - sensor) ** 2))),
        "dfm_rmse": float(np.sqrt(np.mean((cols["tau_dfm"] - sensor) ** 2))),
        "tfob_rmse": float(np.sqrt(np.mean((cols["tau_tfob"] - sensor) ** 2))),
        "trips": float(np.count_nonzero(cols["trip"])),
    }


def run_demo(config: str | None, out: Path, as_json: bool, quick: bool = False) -> int:
    """Run and report; returns 0 when the run behaved (no trips)."""
    console = Console()
    profile = _profile(quick)
    path = config if config is not None else str(DEFAULT_CONFIG)
    results: dict[str, dict[str, float]] = {}
    traces: dict[str, dict[str, np.ndarray[Any, Any]]] = {}
    t0 = time.perf_counter()
    for estimator in ("dfm", "tfob", "kalman"):
        cfg = load_config(path, {"control.estimator": estimator})
        with Lockstep(cfg) as ls:
            ls.bring_up()
            cols = ls.run_profile(profile, settle=0.0)
        results[estimator] = step_metrics(cols)
        traces[estimator] = cols
    elapsed = time.perf_counter() - t0
    simulated = 3 * profile.duration
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "profile": profile.name,
        "omega_q_hz": cfg.control.omega_q_hz,
        "rate_hz": cfg.loop.rate_hz,
        "results": results,
        "simulated_s": simulated,
        "wall_s": elapsed,
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    plot = _plot(traces, out / "demo_step.png", results, cfg.control.omega_q_hz)
    if as_json:
        print(json.dumps(summary, indent=2))
    else:
        table = Table(title=f"{profile.name}: PD with feed-forward on the simulated SEA (paper's Table)")
        table.add_column("feedback estimator")
        for col in ("steady-state error", "overshoot", "tracking RMSE", "estimate RMSE", "trips"):
            table.add_column(col, justify="right")
        for name, r in results.items():
            label = name.upper() + (f" {cfg.control.omega_q_hz:g} Hz" if name == "tfob" else "")
            table.add_row(
                label,
                f"{r['steady_state_error']:+.3f} N m",
                f"{r['overshoot']:.3f} N m",
                f"{r['tracking_rmse']:.3f} N m",
                f"{r['estimate_rmse']:.3f} N m",
                f"{int(r['trips'])}",
            )
        console.print(table)
        console.print(
            f"{simulated:.0f} s simulated in {elapsed:.1f} s ({simulated / elapsed:.1f}x real time). "
            f"Torques are the bench torque sensor's; the DFM keeps the mechanical offset as "
            f"steady-state error, TFOB removes it. Plot: {plot}"
        )
    ok = all(r["trips"] == 0 for r in results.values()) and all(
        math.isfinite(v) for r in results.values() for v in r.values()
    )
    return 0 if ok else 1


#: How each estimator's run is drawn, bottom to top: TFOB-PD (the paper's) last, thin and on top
#: of a wide pale Kalman-PD trace, since the two nearly coincide.
_STEP_STYLES: dict[str, dict[str, Any]] = {
    "dfm": {"color": "tab:green", "lw": 1.4, "zorder": 2.0},
    "kalman": {"color": "tab:brown", "lw": 3.5, "alpha": 0.45, "zorder": 3.0},
    "tfob": {"color": "tab:red", "lw": 1.0, "zorder": 4.0},
}
_STEP_NAMES = {
    "dfm": "DFM-PD (spring deformation)",
    "tfob": "TFOB-PD (transmission-force observer)",
    "kalman": "Kalman-PD (Kalman filter)",
}


def step_figure(
    traces: dict[str, dict[str, np.ndarray[Any, Any]]],
    results: dict[str, dict[str, float]] | None = None,
    omega_q_hz: float | None = None,
) -> Any:
    """The step as the torque sensor saw it under each estimator, and the tracking error on a
    scale set by a high percentile of |error| (the step's transients clipped, and said so)."""
    from sea_daemon.plotting import new_figure, scale_error_axis

    fig = new_figure(9, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    first = next(iter(traces.values()))
    t = first["t"] - first["t"][0]
    ax1.plot(t, first["tau_ref"], color="black", ls=(0, (4, 2)), lw=1.0, zorder=1.0, label="reference")
    order = sorted(traces, key=lambda n: float(_STEP_STYLES.get(n, {}).get("zorder", 2.0)))
    errors = []
    for name in order:
        cols = traces[name]
        style = _STEP_STYLES.get(name, {"lw": 1.0, "zorder": 2.0})
        label = _STEP_NAMES.get(name, f"{name.upper()}-PD")
        if name == "tfob" and omega_q_hz is not None:
            label = f"TFOB-PD (transmission-force observer, omega_Q {omega_q_hz:g} Hz)"
        r = (results or {}).get(name)
        if r is not None:
            label += f": steady-state error {round(r['steady_state_error'], 2) + 0.0:+.2f} N m"
        tn = cols["t"] - cols["t"][0]
        ax1.plot(tn, cols["tau_sensor"], label=label, **style)
        err = cols["tau_ref"] - cols["tau_sensor"]
        errors.append(err)
        ax2.plot(tn, err, **style)
    ax1.set_ylabel("output torque, torque sensor [N m]")
    ax1.set_title(
        "6 N m step on the simulated SEA: PD with feed-forward, each feedback estimator", fontsize=10
    )
    ax1.legend(fontsize=8, loc="center right")
    ax2.axhline(0.0, color="black", lw=0.5, zorder=1.0)
    scale_error_axis(ax2, errors, "tracking error")
    ax2.set_ylabel("reference - sensor [N m]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def _plot(
    traces: dict[str, dict[str, np.ndarray[Any, Any]]],
    path: Path,
    results: dict[str, dict[str, float]] | None = None,
    omega_q_hz: float | None = None,
) -> str:
    step_figure(traces, results, omega_q_hz).savefig(path, dpi=100)
    return str(path)
