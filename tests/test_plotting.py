"""The plots' shared helpers: estimates named in words, error axes scaled past the spikes."""

from __future__ import annotations

import numpy as np
import pytest

from sea_daemon.control.law import Estimator
from sea_daemon.plotting import (
    ESTIMATOR_COLUMNS,
    ESTIMATOR_WORDS,
    error_scale,
    fed_back,
    new_figure,
    scale_error_axis,
    signal_limits,
)


def test_estimator_codes_match_the_control_laws() -> None:
    assert {e.value for e in Estimator} == set(ESTIMATOR_WORDS) == set(ESTIMATOR_COLUMNS)
    assert ESTIMATOR_COLUMNS[Estimator.TFOB] == "tau_tfob" and ESTIMATOR_WORDS[Estimator.DFM] == "DFM"


def test_fed_back_names_the_estimator_from_telemetry_else_from_the_recorded_name() -> None:
    assert fed_back(np.full(10, 2.0), "dfm") == ("TFOB", 2)  # the telemetry wins
    assert fed_back(np.array([0.0, 0.0, 3.0]), "dfm") == ("switched during the run", None)
    assert fed_back(None, "kalman") == ("Kalman", 3)
    assert fed_back(None, None) == ("unknown", None)


def test_the_error_scale_follows_the_bulk_not_the_spikes() -> None:
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 0.02, 8000)
    e[1000:1030] = 6.0  # a step's transient: 30 ms of 8 s
    lim, peak = error_scale([e, np.array([np.nan])])
    assert peak == 6.0 and 0.04 < lim < 0.2
    fig = new_figure(4, 3)
    ax = fig.subplots()
    assert scale_error_axis(ax, [e], "tracking error") == pytest.approx(lim)
    assert ax.get_ylim() == pytest.approx((-lim, lim)) and "peaks reach 6 N m" in ax.get_title()
    calm = rng.normal(0.0, 0.02, 100)  # nothing beyond the scale: nothing said
    scale_error_axis(ax, [calm], "tracking error")
    assert ax.get_title() == "tracking error" and ax.get_ylim()[1] <= 1.05 * np.max(np.abs(calm))


def test_signal_limits_span_the_signals_with_a_margin() -> None:
    lo, hi = signal_limits([np.array([0.0, 6.0]), np.array([np.nan, -1.0])])
    assert lo < -1.0 and 6.0 < hi < 7.0
    assert signal_limits([]) == (-1.0, 1.0)
