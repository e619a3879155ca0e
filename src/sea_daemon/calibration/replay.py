"""Re-run the control law offline on recorded telemetry, e.g. to sweep omega_Q over one recording.

The law is pure (`control.law.law_step`), so feeding it the recorded measurements and reference
with the recording's own configuration reproduces the recorded command cycle for cycle; with
another omega_Q the fed-back estimate (DFM in the recording) and hence the command stay the
same, while the TFOB estimate is the one that omega_Q would have produced. Only the law's public
API is used, so the replay follows the law as it evolves. `replay` also returns how far its
command drifted from the recorded one: the caller can check that the replay is faithful.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sea_daemon.assembly import law_params
from sea_daemon.config import Config
from sea_daemon.control.filters import hz_to_rad_s
from sea_daemon.control.law import LawInputs, law_init, law_step, make_law

Array = NDArray[np.float64]

__all__ = ["replay"]


def replay(
    cols: dict[str, np.ndarray[Any, Any]], cfg: Config, omega_q_hz: float, *, skip: int = 0
) -> tuple[dict[str, Array], float]:
    """Estimates of every row of `cols` from row `skip` on, under `cfg` with `omega_q_hz`.

    Returns ({'tau_tfob', 'tau_mdob', 'tau_dfm', 'tau_kalman', 'tau_m'}: arrays, largest
    |replayed - recorded command| [N m] after the first 10 rows).
    """
    params = dataclasses.replace(law_params(cfg), omega_q=hz_to_rad_s(omega_q_hz))
    coeffs = make_law(params)
    t = cols["t"][skip:]
    theta_m = cols["theta_m"][skip:]
    theta_s = cols["theta_s"][skip:]
    tau_sensor = cols["tau_sensor"][skip:]
    tau_ref = cols["tau_ref"][skip:]
    tau_cmd = cols["tau_cmd"][skip:]
    held = float(cols["tau_cmd"][skip - 1]) if skip > 0 else 0.0
    state = law_init(coeffs, float(t[0]), float(theta_m[0]), float(theta_s[0]), tau_m_applied=held)
    n = t.size
    out = {k: np.empty(n) for k in ("tau_tfob", "tau_mdob", "tau_dfm", "tau_kalman", "tau_m")}
    for k in range(n):
        state, o = law_step(
            coeffs,
            state,
            LawInputs(
                float(t[k]), float(theta_m[k]), float(theta_s[k]), float(tau_sensor[k]), float(tau_ref[k])
            ),
        )
        out["tau_tfob"][k] = o.tau_tfob
        out["tau_mdob"][k] = o.tau_mdob
        out["tau_dfm"][k] = o.tau_dfm
        out["tau_kalman"][k] = o.tau_kalman
        out["tau_m"][k] = o.tau_m
    drift = float(np.max(np.abs(out["tau_m"][10:] - tau_cmd[10:]))) if n > 10 else math.nan
    return out, drift
