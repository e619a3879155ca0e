"""Control-law figure: one cycle of TFOB + PD + safety in plain floats against numpy scalars.

The cycle is what the engine runs: `law_step` (velocity, DFM, mDOB/TFOB, Kalman, PD, bumpless
transfer, saturation, slew), the `SafetyInputs` built from its output, and `safety_step`. The
baseline runs the very same functions with every float of the coefficients, state and inputs
turned into `np.float64` (the same equations as numpy scalar operations), and is checked to give
the same command to 1e-9 N m before anything is timed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from sea_daemon.assembly import law_params, safety_limits
from sea_daemon.bench.common import Mode, interleaved_best_us
from sea_daemon.config import Config
from sea_daemon.control.law import LawCoeffs, LawInputs, LawState, law_init, law_step, make_law
from sea_daemon.control.safety import SafetyInputs, SafetyLimits, SafetyState, safety_init, safety_step


def to_numpy_scalars(x: Any) -> Any:
    """A copy of `x` with every float (in dataclasses, named tuples, tuples) as np.float64."""
    if type(x) is float:
        return np.float64(x)
    if isinstance(x, tuple):
        items = [to_numpy_scalars(v) for v in x]
        return type(x)(*items) if hasattr(x, "_fields") else tuple(items)
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        changes = {f.name: to_numpy_scalars(getattr(x, f.name)) for f in dataclasses.fields(x) if f.init}
        return dataclasses.replace(x, **changes)
    return x


def control_cycle(
    c: LawCoeffs,
    s: LawState,
    inp: LawInputs,
    lim: SafetyLimits,
    ss: SafetyState,
    tau_prev: float,
    ages: tuple[float, float, float],
) -> tuple[LawState, SafetyState, float]:
    """law_step, SafetyInputs from its output (as Engine.cycle builds them) and safety_step."""
    s, out = law_step(c, s, inp)
    x = SafetyInputs(
        tau_cmd=out.tau_m,
        tau_cmd_prev=tau_prev,
        saturated=bool(out.flags & 1),
        theta_s=inp.theta_s,
        omega_m=out.omega_m if out.omega_m == out.omega_m else 0.0,
        theta_out=inp.theta_m - inp.theta_s,
        current=2.0,
        ages=ages,
        seqs=(7, 7, 7),
        drive_fault=False,
        bus_error=False,
        bus_off=False,
        tau_dfm=out.tau_dfm,
        tau_hat=out.tau_hat,
        tau_sensor=inp.tau_sensor,
        overrun=False,
        command_age=0.0,
    )
    ss, _trip = safety_step(lim, ss, x)
    return s, ss, out.tau_m


def _warm_state(c: LawCoeffs, dt: float) -> tuple[LawState, LawInputs]:
    """Law state after 200 cycles of a 2 N m, 5 Hz sine held against a stiff spring."""
    k_s = c.dfm.K_s
    s = law_init(c, 0.0, 0.0, 0.0)
    inp = LawInputs(0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(1, 201):
        t = k * dt
        tau = 2.0 * math.sin(2 * math.pi * 5.0 * t)
        inp = LawInputs(t, tau / k_s * 1.2, tau / k_s, tau, tau)
        s, _ = law_step(c, s, inp)
    return s, inp._replace(t=inp.t + dt)


def measure(mode: Mode, cfg: Config) -> dict[str, Any]:
    """The `law_step` section: us per control cycle in floats (`us`) and numpy scalars."""
    rate = cfg.loop.rate_hz
    c = make_law(law_params(cfg, rate))
    lim = safety_limits(cfg, rate)
    s, inp = _warm_state(c, 1.0 / rate)
    ss = safety_init(3)
    ages = (2e-4, 2e-4, 2e-4)
    f_args = (c, s, inp, lim, ss, 0.01, ages)
    n_args = tuple(to_numpy_scalars(a) for a in f_args)
    _, _, u_f = control_cycle(*f_args)
    n_state, _, u_n = control_cycle(*n_args)
    if not (isinstance(u_n, np.floating) and abs(float(u_n) - u_f) <= 1e-9):
        raise AssertionError(f"numpy-scalar law disagrees: {u_n!r} vs {u_f!r}")
    if type(n_state.obs.q_tau_prev) is not np.float64:
        raise AssertionError("the baseline's observer state is not numpy scalars")
    us, numpy_us, law_only_us = interleaved_best_us(
        [
            lambda: control_cycle(*f_args),
            lambda: control_cycle(*n_args),
            lambda: law_step(c, s, inp),
        ],
        mode.timeit_number,
        mode.timeit_repeat,
    )
    return {
        "us": us,
        "numpy_us": numpy_us,
        "law_step_only_us": law_only_us,
        "estimator": cfg.control.estimator,
        "speedup_vs_numpy": numpy_us / us,
    }
