"""PNG plots of the tuning curves (matplotlib Agg canvas; I/O only when a function is called).

Uses ``matplotlib.figure.Figure`` with an Agg canvas directly, so importing or calling this never
changes the process-wide matplotlib backend.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from sea_daemon.control.tuning import PaperCurves, Recommendation

__all__ = ["plot_paper_curves", "plot_recommendation"]


def plot_paper_curves(curves: Sequence[PaperCurves], path: str | Path) -> Path:
    """Plot eq. (opt) TFOB and DFM sides vs omega_Q [Hz] for each H; write a PNG to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    for c in curves:
        f = c.omega_q / (2.0 * math.pi)
        ax1.loglog(f, c.tfob, label=f"TFOB, H={c.H:g}")
        ax2.loglog(f, c.simple_tfob, label=f"H={c.H:g}")
    if curves:
        f0 = curves[0].omega_q / (2.0 * math.pi)
        ax1.loglog(f0, curves[0].dfm, "k", lw=2.5, label="DFM")
        ax2.loglog(f0, curves[0].simple_dfm, "k", lw=2.5, label="K_s")
    ax1.set_title("paper eq. (opt), infinity norms")
    ax2.set_title("simplified condition")
    for ax in (ax1, ax2):
        ax.set_xlabel("omega_Q [Hz]")
        ax.set_ylabel("[Nm/rad]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    return out


def plot_recommendation(rec: Recommendation, path: str | Path) -> Path:
    """Plot predicted TFOB RMSE [Nm] and its parts vs omega_Q [Hz]; write a PNG to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    f = rec.omega_q_grid / (2.0 * math.pi)
    ax.semilogx(f, rec.rmse, "b", lw=2, label="TFOB total")
    ax.semilogx(f, rec.offset, "--", label="offset through 1-Q")
    ax.semilogx(f, rec.motor_noise, "--", label="motor encoder through Q(Js+B)s")
    ax.semilogx(f, rec.spring_noise, "--", label="spring encoder through 1-Q")
    ax.axhline(rec.dfm_rmse, color="r", label="DFM")
    ax.axvline(rec.omega_q_hz, color="k", ls=":", label=f"best {rec.omega_q_hz:.2f} Hz")
    ax.set_xlabel("omega_Q [Hz]")
    ax.set_ylabel("predicted estimation RMSE [Nm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    return out
