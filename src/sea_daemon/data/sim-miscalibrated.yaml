# The simulated SEA with a deliberately WRONG nominal actuator section: what `sea calibrate --sim`
# starts from (the default for --sim). The `sim` section holds the true parameters (the paper's
# Table, as in cpea.yaml beside this file); the `actuator` section is off by a documented amount:
#
#   J_m  +20 %   (7.5e-5 instead of 6.25e-5 kg m^2, motor side)
#   B_m  +20 %   (1.2276e-4 instead of 1.023e-4 N m s/rad, motor side)
#   K_s  +10 %   (5445 instead of 4950 N m/rad)
#
# and the direction-dependent DFM offset (sim.mech_offset 1 N m, flipping over a tanh width of
# sim.mech_offset_width 0.3 N m) is unknown to it (control.dfm_offset 0). The calibration must
# recover the truth: K_s within 2 %, the offset width within 20 %, J_m and B_m within 10 %.
#
# Why K_s +10 % and not -10 %: with the output fixed, J_m and B_m barely change the TFOB-PD
# estimation error (the motor hardly moves), while a LOW K_s scales the DFM down and so happens
# to cancel part of the +-1 N m offset error: on the 6 N m step the uncalibrated -10 % config
# estimates better (0.092 N m RMS) than the true K_s does (0.114). A high K_s adds to it. Both
# directions are measured in the issue-8 note.
actuator:
  id: cpea-sim-01
  motor_inertia_motor: 7.5e-5       # true 6.25e-5 (+20 %)
  motor_damping_motor: 1.2276e-4    # true 1.023e-4 (+20 %)
  gear_ratio: 100
  spring_stiffness: 5445            # true 4950 (+10 %)
  load_inertia: 0.216
  load_damping: 0.0005
  motor_encoder_counts_per_turn: 2000
  spring_encoder_bits: 19
  torque_constant_motor: 0.0955
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  node_ids: {host: 1, drive: 2, spring: 3, tsensor: 4}
loop:
  rate_hz: 1000
control:
  estimator: tfob
  omega_q_hz: 5.0
  kp: 1.0
  kd: 0.014
  feedforward: true
  dfm_offset: 0.0
limits:
  torque_max: 20.0
  torque_slew: 4000.0
  deflection_max: 0.006
drive:
  watchdog_ms: 20
sim:
  seed: 1
  load: fixed
  motor_inertia_motor: 6.25e-5
  motor_damping_motor: 1.023e-4
  gear_ratio: 100
  spring_stiffness: 4950
  mech_offset: 1.0
  mech_offset_width: 0.3
  tsensor_noise_std: 0.02
  tsensor_offset: 0.0
calibration: ""                     # `sea daemon --calibration <what sea calibrate --sim wrote>`
