"""Time one law_step in plain floats (not a test: run it, read the numbers).

.venv/bin/python tests/control/bench_law.py

One line per estimator and option set, then the engine's whole control cycle (law + safety)
in floats against numpy scalars, the `law_step` figure of `sea bench` (`sea_daemon.bench.law`).
"""

from __future__ import annotations

import timeit

from sea_daemon.bench.common import MODES
from sea_daemon.bench.law import measure
from sea_daemon.config import load_config
from sea_daemon.control.law import Estimator, LawInputs, LawParams, law_init, law_step, make_law
from sea_daemon.control.pd import PdParams


def main() -> None:
    """Print per-estimator law_step times and the suite's cycle figure."""
    inp = LawInputs(0.001, 1e-4, 2e-5, 0.1, 1.0)
    n = 100_000
    for est in Estimator:
        for extras in (False, True):
            p = LawParams(
                estimator=est,
                pd=PdParams(ki=1.0, tau_d=0.002) if extras else PdParams(),
                velocity_tau=0.001 if extras else 0.0,
            )
            c = make_law(p)
            s = law_init(c, 0.0, 0.0, 0.0)
            best = min(timeit.repeat(lambda c=c, s=s: law_step(c, s, inp), number=n, repeat=5))
            label = "I+filters" if extras else "paper PD"
            print(f"{est.name:7s} {label:9s} {best / n * 1e6:5.2f} us per law_step")
    r = measure(MODES["quick"], load_config())
    print(
        f"control cycle (law_step + SafetyInputs + safety_step, {r['estimator']}): "
        f"{r['us']:.2f} us in floats, {r['numpy_us']:.2f} us in numpy scalars"
    )


if __name__ == "__main__":
    main()
