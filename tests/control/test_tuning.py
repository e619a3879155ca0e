"""omega_Q tuning: the paper's curves (pitfall 4) and the variance-based recommender."""

from __future__ import annotations

import math

import numpy as np
import pytest
from control_helpers import REF_FREQS_HZ, Recording
from test_estimators import offline_tfob

from sea_daemon.control.model import PAPER_MODEL, h_ratio
from sea_daemon.control.tuning import (
    frequency_grid,
    paper_condition_curves,
    predict_tfob_rmse,
    recommend_omega_q,
)

M = PAPER_MODEL
OQ = 2 * math.pi * np.logspace(-1, 1, 21)  # 0.1 .. 10 Hz


def paper_bench(**kw: object):  # type: ignore[no-untyped-def]
    args: dict[str, object] = {
        "dt": 1e-3,
        "motor_counts_per_turn": 2000,
        "spring_bits": 19,
        "offset_nm": 1.0,
        "ref_freqs_hz": REF_FREQS_HZ,
    }
    args.update(kw)
    return recommend_omega_q(M, **args)  # type: ignore[arg-type]


def test_frequency_grid_reaches_nyquist() -> None:
    w = frequency_grid(1e-3)
    assert w[-1] == pytest.approx(math.pi / 1e-3)


@pytest.mark.parametrize("H", [2.0**k for k in range(-1, 12)])
def test_paper_condition_has_no_interior_optimum(H: float) -> None:
    """Pitfall 4: TFOB side smallest at the lowest omega_Q and never below the DFM side."""
    c = paper_condition_curves(M, OQ, H=H, dt=1e-3)
    assert int(np.argmin(c.tfob)) == 0
    assert np.all(c.tfob >= c.dfm)
    # the simplified form is degenerate: its first term is K_s for every omega_Q
    np.testing.assert_allclose(c.simple_spring, M.K_s, rtol=1e-3)
    assert np.all(c.simple_tfob >= c.simple_dfm)


def test_paper_curves_terms_trade_off() -> None:
    """The two TFOB terms do move in opposite directions with omega_Q, as the paper plots."""
    c = paper_condition_curves(M, OQ, H=h_ratio(2000, 100, 19), dt=1e-3)
    assert np.all(np.diff(c.tfob_motor) > 0)
    assert np.all(np.diff(c.tfob_spring) <= 1e-9 * c.tfob_spring[0])


def test_recommender_interior_optimum_paper_bench() -> None:
    rec = paper_bench()
    assert rec.interior
    assert 1.0 < rec.omega_q_hz < 10.0
    assert float(np.min(rec.rmse)) < 0.5 * rec.dfm_rmse
    assert rec.dfm_rmse == pytest.approx(1.0, abs=0.01)


def test_recommender_without_offset_has_no_reason_for_tfob() -> None:
    """Pitfall 5: with no mechanical error the DFM is best and TFOB worsens as omega_Q rises."""
    rec = paper_bench(offset_nm=0.0)
    assert not rec.interior
    assert int(np.argmin(rec.rmse)) == 0
    assert np.all(np.diff(rec.rmse) > 0)


def test_optimum_moves_down_with_faster_loop_same_encoder() -> None:
    """Pitfall 6: more differentiator noise per sample at higher rates."""
    slow = paper_bench(dt=1e-3)
    fast = paper_bench(dt=2e-4)
    assert fast.omega_q < slow.omega_q


def test_optimum_moves_up_with_better_motor_encoder() -> None:
    assert paper_bench(motor_counts_per_turn=8000).omega_q > paper_bench().omega_q


def test_velocity_lowpass_reduces_motor_noise_part() -> None:
    kw = {
        "dt": 1e-3,
        "motor_counts_per_turn": 2000,
        "spring_bits": 19,
        "offset_nm": 1.0,
        "ref_freqs_hz": REF_FREQS_HZ,
    }
    raw = predict_tfob_rmse(M, 2 * math.pi * 5, **kw)  # type: ignore[arg-type]
    lp = predict_tfob_rmse(M, 2 * math.pi * 5, velocity_tau=0.002, **kw)  # type: ignore[arg-type]
    assert lp.motor_noise < raw.motor_noise
    # the law matches F on the DFM path: the offset passes 1 - Q F, a little more than 1 - Q
    assert raw.offset < lp.offset < 1.1 * raw.offset


def test_prediction_agrees_with_simulation(bench_recording: Recording) -> None:
    """The prediction is conservative (never optimistic, at most 2.5x the simulated RMSE: the
    white-noise quantization model is pessimistic for slow motion) and its optimum lies within
    a factor 2 of the simulated one."""
    freqs = [1.0, 2.0, 3.0, 5.0, 7.0, 10.0]
    sim = []
    for f in freqs:
        errs = [
            (offline_tfob(r, 2 * math.pi * f) - r["tau_true"])[r["t"] >= 1.0] for r in bench_recording.runs
        ]
        sim.append(float(np.sqrt(np.mean(np.concatenate(errs) ** 2))))
    rec = paper_bench(omega_q_grid=2 * math.pi * np.array(freqs), offset_width_nm=0.25)
    ratio = rec.rmse / np.array(sim)
    print("sim", np.round(sim, 3), "pred", np.round(rec.rmse, 3))
    assert np.all((ratio > 1.0) & (ratio < 2.5))
    f_sim = freqs[int(np.argmin(sim))]
    assert 0.5 < rec.omega_q_hz / f_sim < 2.0
