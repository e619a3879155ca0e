"""DFM, mDOB and TFOB against hand-computed sequences and their defining properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from control_helpers import Recording
from scipy import signal

from sea_daemon.control.estimators import (
    DfmParams,
    LookupTableCorrection,
    MdobState,
    ObserverCoeffs,
    TfobState,
    dfm,
    mdob_init,
    mdob_step,
    observer_coeffs,
    tfob_init,
    tfob_step,
)
from sea_daemon.control.filters import (
    Discretization,
    FirstOrderCoeffs,
    velocity_coeffs,
    velocity_init,
    velocity_step,
)
from sea_daemon.control.model import PAPER_MODEL

DT = 1e-3


def test_dfm_hand_values() -> None:
    assert dfm(DfmParams(K_s=4950.0), 0.001) == pytest.approx(4.95)
    assert dfm(DfmParams(K_s=4950.0, offset=0.5), 0.001) == pytest.approx(4.45)
    assert dfm(DfmParams(K_s=4950.0), -0.002) == pytest.approx(-9.9)


def test_dfm_lookup_table_hook() -> None:
    lut = LookupTableCorrection.from_points([-0.001, 0.0, 0.001], [1.0, 0.0, -1.0])
    p = DfmParams(K_s=1000.0, offset=0.0, correction=lut)
    assert dfm(p, 0.0005) == pytest.approx(0.5 - 0.5)
    assert dfm(p, -0.00025) == pytest.approx(-0.25 + 0.25)
    assert dfm(p, 0.01) == pytest.approx(10.0 - 1.0)  # held at the end
    with pytest.raises(ValueError):
        LookupTableCorrection.from_points([0.0, 0.0], [1.0, 2.0])


# Round-number coefficients so the sequences can be computed by hand.
HAND = ObserverCoeffs(
    q=FirstOrderCoeffs(b0=0.25, b1=0.25, a1=-0.5),
    qm=FirstOrderCoeffs(b0=2.0, b1=-1.0, a1=-0.5),
    omega_q=1.0,
    dt=DT,
    method=Discretization.TUSTIN,
)


def test_mdob_hand_sequence() -> None:
    s = MdobState(0.0, 0.0, 0.0, 0.0)
    # k=1: tau=4, w=1: Qtau = 1, Qw = 2 -> 1 - 2 = -1
    s, y = mdob_step(HAND, s, 4.0, 1.0)
    assert y == pytest.approx(-1.0)
    # k=2: tau=4, w=1: Qtau = 1 + 1 + 0.5 = 2.5, Qw = 2 - 1 + 1 = 2 -> 0.5
    s, y = mdob_step(HAND, s, 4.0, 1.0)
    assert y == pytest.approx(0.5)
    # k=3: tau=0, w=0: Qtau = 0 + 1 + 1.25 = 2.25, Qw = 0 - 1 + 1 = 0 -> 2.25
    s, y = mdob_step(HAND, s, 0.0, 0.0)
    assert y == pytest.approx(2.25)
    assert s == MdobState(0.0, 2.25, 0.0, 0.0)


def test_tfob_hand_sequence() -> None:
    s = TfobState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # k=1: tau=4, w=1, dfm=2: mdob=-1, Qdfm=0.5 -> tfob = -1 + 2 - 0.5 = 0.5
    s, mdob, tfob = tfob_step(HAND, s, 4.0, 1.0, 2.0)
    assert (mdob, tfob) == (pytest.approx(-1.0), pytest.approx(0.5))
    # k=2: dfm=2: Qdfm = 0.5 + 0.5 + 0.25 = 1.25 -> tfob = 0.5 + 2 - 1.25 = 1.25
    s, mdob, tfob = tfob_step(HAND, s, 4.0, 1.0, 2.0)
    assert (mdob, tfob) == (pytest.approx(0.5), pytest.approx(1.25))


@pytest.mark.parametrize("method", list(Discretization))
def test_tfob_components_match_scipy_filters(method: Discretization) -> None:
    """TFOB = Q tau_m - Q(Js+B) omega + (1-Q) dfm with scipy-discretized continuous TFs."""
    m = PAPER_MODEL
    wq = 2 * math.pi * 3.0
    c = observer_coeffs(m, wq, DT, method)
    rng = np.random.default_rng(3)
    tau, w, d = rng.normal(size=(3, 400))
    s = TfobState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    s_m = mdob_init()
    got, got_m = [], []
    for k in range(400):
        s, mdob, tf = tfob_step(c, s, float(tau[k]), float(w[k]), float(d[k]))
        s_m, mm = mdob_step(c, s_m, float(tau[k]), float(w[k]))
        got.append(tf)
        got_m.append(mm)
        assert mm == pytest.approx(mdob)
    sm = "bilinear" if method is Discretization.TUSTIN else "zoh"

    def lsim(num: list[float], den: list[float], u: np.ndarray) -> np.ndarray:
        sysd = signal.cont2discrete(signal.tf2ss(num, den), DT, method=sm)
        return signal.dlsim(sysd, u)[1][:, 0]

    tq = 1 / wq
    ref = lsim([1.0], [tq, 1.0], tau) - lsim([m.J_out, m.B_out], [tq, 1.0], w) + lsim([tq, 0.0], [tq, 1.0], d)
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-8)


def test_tfob_rejects_constant_dfm_offset_dfm_does_not() -> None:
    c = observer_coeffs(PAPER_MODEL, 2 * math.pi * 5.0, DT)
    tau_s = 3.0
    s = tfob_init(tau_s)
    for _ in range(2000):  # 2 s = 63 time constants
        s, mdob, tfob = tfob_step(c, s, tau_s, 0.0, tau_s + 1.0)
    assert tfob == pytest.approx(tau_s, abs=1e-6)
    assert mdob == pytest.approx(tau_s, abs=1e-6)


def test_tfob_follows_fast_spring_torque_change_through_dfm() -> None:
    """A sudden true change shows up immediately through the (1-Q) DFM path."""
    c = observer_coeffs(PAPER_MODEL, 2 * math.pi * 1.0, DT)
    s = tfob_init(0.0)
    s, _, tfob = tfob_step(c, s, 0.0, 0.0, 2.0)
    assert tfob == pytest.approx(2.0 * (1 - c.q.b0))


def offline_tfob(run: dict[str, np.ndarray], omega_q: float) -> np.ndarray:
    """Re-run the TFOB on a recorded run (same inputs the law saw)."""
    c = observer_coeffs(PAPER_MODEL, omega_q, DT)
    vc = velocity_coeffs(DT)
    p = DfmParams(K_s=PAPER_MODEL.K_s)
    s = tfob_init(dfm(p, 0.0))
    vs = velocity_init(0.0, 0.0)
    out = np.empty(run["t"].size)
    applied = 0.0
    for k in range(run["t"].size):
        w, vs = velocity_step(vc, vs, float(run["t"][k]), float(run["theta_m"][k]))
        s, _, out[k] = tfob_step(c, s, applied, w, dfm(p, float(run["theta_s"][k])))
        applied = float(run["tau_m"][k])
    return out


def test_offline_tfob_reproduces_law_output(bench_recording: Recording) -> None:
    run = bench_recording.runs[4]
    np.testing.assert_allclose(offline_tfob(run, 2 * math.pi * 5.0), run["tau_tfob"], atol=1e-9)


def test_tfob_beats_dfm_with_direction_dependent_offset(bench_recording: Recording) -> None:
    """docs/tfob-notes.md reference table: DFM about 0.94 Nm, TFOB at 5 Hz about 0.23 Nm."""
    dfm_rmse = bench_recording.rmse("tau_dfm")
    tfob_rmse = bench_recording.rmse("tau_tfob")
    assert dfm_rmse == pytest.approx(0.94, abs=0.05)
    assert tfob_rmse < 0.35 * dfm_rmse
