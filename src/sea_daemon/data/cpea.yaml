# The cPEA of the paper (Table "Physical Parameters of the SEA in the Experiment Setup").
# Schema with units and ranges: `sea config --schema`. Every key is checked; a typo is an error.
actuator:
  id: cpea-sim-01
  motor_inertia_motor: 6.25e-5      # J_m [kg m^2], motor side (output side: J_m N^2 = 0.625)
  motor_damping_motor: 1.023e-4     # B_m [N m s/rad], motor side (output side: 1.023)
  gear_ratio: 100                   # N
  spring_stiffness: 4950            # K_s [N m/rad]
  load_inertia: 0.216               # J_l [kg m^2]
  load_damping: 0.0005              # B_l [N m s/rad]
  motor_encoder_counts_per_turn: 2000   # the paper's H = 2.621 uses 2000 (not the x4 8000)
  spring_encoder_bits: 19
  torque_constant_motor: 0.0955     # k_t [N m/A]
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  node_ids: {host: 1, drive: 2, spring: 3, tsensor: 4}
loop:
  rate_hz: 1000
  realtime:
    sched_fifo_priority: 80
    mlockall: true
    spin_us: 200
control:
  estimator: tfob
  omega_q_hz: 5.0
  kp: 1.0
  kd: 0.014
  feedforward: true
limits:
  torque_max: 20.0
  torque_slew: 4000.0
  deflection_max: 0.006
drive:
  watchdog_ms: 20
sim:
  seed: 1
  load: fixed
  mech_offset: 1.0                  # the DFM's direction-dependent offset [N m]
