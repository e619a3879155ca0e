"""Shared data for the control tests: one recorded DFM-feedback run of the paper's bench."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray
from simsea import simulate, sine

from sea_daemon.control.law import Estimator, LawParams, make_law
from sea_daemon.control.model import PAPER_MODEL

DT = 1e-3
REF_FREQS_HZ = (0.2, 0.5, 1.0)
REF_AMPS_NM = (2.0, 4.0, 6.0)
SETTLE_S = 1.0


@dataclass
class Recording:
    """Concatenated runs: per run, measured angles [rad], applied torque [Nm], truth [Nm]."""

    runs: list[dict[str, NDArray[np.float64]]]

    def rmse(self, key: str) -> float:
        errs = [(r[key] - r["tau_true"])[r["t"] >= SETTLE_S] for r in self.runs]
        e = np.concatenate(errs)
        return float(np.sqrt(np.mean(e**2)))


@pytest.fixture(scope="session")
def bench_recording() -> Recording:
    """9 sines (0.2/0.5/1 Hz x 2/4/6 Nm), DFM feedback with feed-forward, 1 kHz, 2000-count
    motor encoder, 19-bit spring encoder, +-1 Nm direction-dependent DFM offset; each run lasts
    one reference period after 1 s of settling (the docs/tfob-notes.md reference experiment)."""
    c = make_law(LawParams(dt=DT, estimator=Estimator.DFM, omega_q=2.0 * math.pi * 5.0))
    runs = []
    for f in REF_FREQS_HZ:
        for a in REF_AMPS_NM:
            r = simulate(c, sine(a, f), SETTLE_S + 1.0 / f, model=PAPER_MODEL, dt=DT)
            runs.append(
                {
                    "t": r.t,
                    "tau_true": r.tau_true,
                    "tau_m": r.tau_m,
                    "theta_m": r.theta_m_meas,
                    "theta_s": r.theta_s_meas,
                    "tau_dfm": r.est("tau_dfm"),
                    "tau_tfob": r.est("tau_tfob"),
                    "tau_kalman": r.est("tau_kalman"),
                }
            )
    return Recording(runs)
