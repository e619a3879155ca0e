"""Pure control maths for the SEA: model, filters, estimators (DFM, mDOB, TFOB, Kalman), PD,
the per-cycle law, safety checks and omega_Q tuning. No I/O, no clock, no threads; everything
on the output side of the gear unless a name ends in ``_motor``."""

from sea_daemon.control.law import (
    Estimator,
    LawCoeffs,
    LawFlag,
    LawInputs,
    LawOutput,
    LawParams,
    LawState,
    law_init,
    law_step,
    make_law,
)
from sea_daemon.control.model import PAPER_KD, PAPER_KP, PAPER_MODEL, SeaModel, h_ratio
from sea_daemon.control.safety import (
    SafetyInputs,
    SafetyLimits,
    SafetyState,
    TripReason,
    clear,
    safety_init,
    safety_step,
)

__all__ = [
    "PAPER_KD",
    "PAPER_KP",
    "PAPER_MODEL",
    "Estimator",
    "LawCoeffs",
    "LawFlag",
    "LawInputs",
    "LawOutput",
    "LawParams",
    "LawState",
    "SafetyInputs",
    "SafetyLimits",
    "SafetyState",
    "SeaModel",
    "TripReason",
    "clear",
    "h_ratio",
    "law_init",
    "law_step",
    "make_law",
    "safety_init",
    "safety_step",
]
