"""`sea calibrate`: identify the actuator on the torque-sensor bench and write its calibration.

`fit` (pure fits), `rig` (the daemon's engine in lockstep or in real time), `routine` (the steps
and their aborts), `store` (the versioned file, its checks and how the daemon applies it),
`report` (markdown + plots), `replay` (the law re-run offline), `command` (the CLI).
"""
