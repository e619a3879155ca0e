"""`sea demo`'s figure: a title, units, the estimators in words, TFOB-PD drawn on top."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from sea_daemon.demo import step_figure


def _traces() -> dict[str, dict[str, np.ndarray[Any, Any]]]:
    t = np.arange(0.0, 3.0, 0.001)
    ref = np.where((t >= 1.0) & (t < 2.0), 6.0, 0.0)
    rng = np.random.default_rng(0)
    out = {}
    for name, offset in (("dfm", 0.5), ("tfob", 0.0), ("kalman", 0.0)):
        sensor = ref - np.where(ref > 0, offset, 0.0) + rng.normal(0.0, 0.02, t.size)
        sensor[1000:1020] += 1.5  # the step's overshoot
        out[name] = {"t": t + 100.0, "tau_ref": ref, "tau_sensor": sensor}
    return out


def test_the_step_figure_has_a_title_units_words_and_tfob_on_top() -> None:
    results = {"dfm": {"steady_state_error": 0.5}, "tfob": {"steady_state_error": -1e-4}}
    fig = step_figure(_traces(), results, omega_q_hz=5.0)
    top, err = fig.axes
    assert "6 N m step" in top.get_title()
    assert top.get_ylabel().endswith("[N m]") and err.get_ylabel().endswith("[N m]")
    assert err.get_xlabel() == "time [s]" and "tracking error" in err.get_title()
    legend = [t.get_text() for t in top.get_legend().get_texts()]
    assert not [x for x in legend if re.search(r"tau_|KALMAN", x)], legend
    assert any(x.startswith("TFOB-PD (transmission-force observer, omega_Q 5 Hz)") for x in legend)
    assert "+0.00 N m" in " ".join(legend) and "-0.00" not in " ".join(legend)
    lines = {str(ln.get_label()).split(" (")[0]: ln for ln in top.get_lines()}
    tfob, kalman = lines["TFOB-PD"], lines["Kalman-PD"]
    assert tfob.get_zorder() > kalman.get_zorder() > lines["reference"].get_zorder()
    assert kalman.get_linewidth() > tfob.get_linewidth()  # the wide trace underneath shows around
    assert err.get_ylim()[1] < 1.4 and "cut at" in err.get_title()  # the 1.5 N m overshoot clipped
