"""The columns of a telemetry record: the contract between the loop that writes them, the
service that fans them out and records them, and the tools that read a recording (profile
metrics, reports). A module of its own so that none of those readers imports the service."""

from __future__ import annotations

__all__ = ["FIELDS", "FIELD_INDEX"]

#: Columns of a telemetry record, in order. Torques [N m] and angles [rad] are output side.
FIELDS: tuple[str, ...] = (
    "t",  # control time [s]
    "cycle",  # cycle number since start
    "tau_ref",  # reference [N m]
    "tau_cmd",  # motor torque command sent, output side [N m]
    "tau_hat",  # estimate fed back [N m]
    "tau_dfm",
    "tau_mdob",
    "tau_tfob",
    "tau_kalman",
    "tau_sensor",  # bench torque sensor [N m], nan when absent
    "theta_m",  # motor angle, output side [rad]
    "theta_s",  # spring deflection [rad]
    "omega_m",  # motor velocity, output side [rad/s]
    "lateness_us",
    "work_us",
    "age_drive_us",
    "age_spring_us",
    "age_tsensor_us",
    "lifecycle",  # Lifecycle index
    "drive_state",  # DriveState
    "trip",  # TripReason code, 0 none
    "estimator",  # Estimator code in use
    "flags",  # LawFlag bits
    "profile_cycle",  # cycle index within the running profile, -1 none
)
FIELD_INDEX = {name: i for i, name in enumerate(FIELDS)}
