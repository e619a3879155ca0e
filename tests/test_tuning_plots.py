"""The plot helpers write real PNG files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sea_daemon.control.model import PAPER_MODEL
from sea_daemon.control.tuning import paper_condition_curves, recommend_omega_q
from sea_daemon.tuning_plots import plot_paper_curves, plot_recommendation


def test_plots_write_png(tmp_path: Path) -> None:
    oq = 2 * math.pi * np.logspace(-1, 1, 5)
    curves = [paper_condition_curves(PAPER_MODEL, oq, H=h, dt=1e-3) for h in (0.5, 2.62)]
    p1 = plot_paper_curves(curves, tmp_path / "paper.png")
    rec = recommend_omega_q(PAPER_MODEL, dt=1e-3, motor_counts_per_turn=2000, spring_bits=19, offset_nm=1.0)
    p2 = plot_recommendation(rec, tmp_path / "rec.png")
    for p in (p1, p2):
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 5000
