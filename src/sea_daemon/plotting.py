"""Shared pieces of the PNG plots (`sea report`, `sea demo`): names in words, styles, error scales.

Telemetry columns are named for people (a legend says "TFOB estimate", not `tau_tfob`), the
signal a reader looks for is drawn on top (a higher zorder), and error panels are scaled to a
high percentile of |error| so that the few cycles of a step's transient do not flatten the rest;
what lies beyond that scale is clipped and the panel says so. Figures are built on a bare
`Figure` with an Agg canvas: no pyplot, no global backend.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

#: Telemetry estimate columns in words (control.law computes all of them every cycle).
ESTIMATE_LABELS = {
    "tau_dfm": "deformation (DFM)",
    "tau_mdob": "mDOB estimate",
    "tau_tfob": "TFOB estimate",
    "tau_kalman": "Kalman estimate",
}
#: One colour per signal, the same in every figure.
COLORS = {
    "tau_ref": "black",
    "tau_cmd": "0.55",
    "tau_sensor": "tab:blue",
    "tau_hat": "tab:orange",
    "tau_dfm": "tab:green",
    "tau_mdob": "tab:purple",
    "tau_tfob": "tab:red",
    "tau_kalman": "tab:brown",
}
#: Drawing order, bottom to top: the command behind everything, the fed-back estimate on top.
ZORDER = {"tau_cmd": 1.0, "tau_ref": 2.0, "tau_estimate": 2.5, "tau_sensor": 3.0, "tau_hat": 4.0}
#: Estimator codes of the telemetry's `estimator` column (control.law.Estimator) in words, and
#: the column each one feeds back.
ESTIMATOR_WORDS = {0: "DFM", 1: "mDOB", 2: "TFOB", 3: "Kalman", 4: "torque sensor"}
ESTIMATOR_COLUMNS = {0: "tau_dfm", 1: "tau_mdob", 2: "tau_tfob", 3: "tau_kalman", 4: "tau_sensor"}
_NAME_CODES = {"dfm": 0, "mdob": 1, "tfob": 2, "kalman": 3, "sensor": 4}
#: Error panels span this percentile of |error| times ERROR_MARGIN (at least ERROR_FLOOR N m): a
#: step's transient (20 to 40 ms per step) stays under 2.5 % of a profile's samples.
ERROR_PERCENTILE = 97.5
ERROR_MARGIN = 2.0
ERROR_FLOOR = 1e-3


def new_figure(width_in: float, height_in: float) -> Any:
    """A matplotlib Figure with its own Agg canvas (thread-safe, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig


def fed_back(codes: Any, name: str | None) -> tuple[str, int | None]:
    """Which estimate the loop fed back, in words, and its Estimator code.

    From the telemetry's `estimator` column when it has one value throughout ("switched" and
    None when it changed during the run), else from the recorded estimator `name`.
    """
    if codes is not None:
        values = np.unique(np.asarray(codes, dtype=np.float64)[np.isfinite(codes)])
        if values.size == 1 and int(values[0]) in ESTIMATOR_WORDS:
            return ESTIMATOR_WORDS[int(values[0])], int(values[0])
        if values.size > 1:
            return "switched during the run", None
    code = _NAME_CODES.get(str(name).lower()) if name else None
    if code is None:
        return str(name) if name else "unknown", None
    return ESTIMATOR_WORDS[code], code


def error_scale(errors: Iterable[Any]) -> tuple[float, float]:
    """(y limit, largest |error|) [N m] over `errors`: the limit is ERROR_PERCENTILE of |error|
    times ERROR_MARGIN, never beyond the largest value (nothing to clip then)."""
    finite = [np.abs(e[np.isfinite(e)]) for e in (np.asarray(x, dtype=np.float64) for x in errors)]
    values = np.concatenate(finite) if finite else np.zeros(0)
    if values.size == 0:
        return 1.0, 0.0
    peak = float(np.max(values))
    lim = ERROR_MARGIN * float(np.percentile(values, ERROR_PERCENTILE))
    return max(ERROR_FLOOR, min(lim, 1.05 * peak)), peak


def signal_limits(signals: Iterable[Any], margin: float = 0.12) -> tuple[float, float]:
    """(low, high) [N m] spanning the finite values of `signals`, widened by `margin` of the
    span on each side (at least 0.1 N m), for an axis that other traces must not rescale."""
    finite = [a[np.isfinite(a)] for a in (np.asarray(x, dtype=np.float64) for x in signals)]
    values = np.concatenate(finite) if finite else np.zeros(0)
    if values.size == 0:
        return -1.0, 1.0
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = max(0.1, margin * (hi - lo))
    return lo - pad, hi + pad


def scale_error_axis(ax: Any, errors: Iterable[Any], title: str) -> float:
    """Scale `ax` to ±error_scale(errors) and title it, saying what was clipped; returns the limit."""
    lim, peak = error_scale(errors)
    ax.set_ylim(-lim, lim)
    if peak > lim:
        title += (
            f"\n(cut at ±{lim:.3g} N m: {ERROR_MARGIN:g}x its {ERROR_PERCENTILE:g}th percentile; "
            f"peaks reach {peak:.3g} N m)"
        )
    ax.set_title(title, fontsize=9)
    return lim


__all__ = [
    "COLORS",
    "ESTIMATE_LABELS",
    "ESTIMATOR_COLUMNS",
    "ESTIMATOR_WORDS",
    "ZORDER",
    "error_scale",
    "fed_back",
    "new_figure",
    "scale_error_axis",
    "signal_limits",
]
