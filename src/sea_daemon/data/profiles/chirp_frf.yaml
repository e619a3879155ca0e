# Frequency-response identification of the force loop: a logarithmic chirp from 0.5 to 40 Hz
# around a 4 N m offset (amplitude 2 N m, so the torque never crosses zero, where the
# mechanical offset of the transmission flips and the loop is least linear). The band covers the
# cPEA's force-loop resonance (about 20 Hz with Kp 1, Kd 0.014, fixed output). `sea report`
# estimates tau_sensor / tau_ref with scipy's csd/welch (H1, with coherence) and draws it over
# the analytic closed loop of control/model.py (closed_loop, perfect estimate).
name: chirp_frf
description: log chirp 0.5-40 Hz, 2 N m around 4 N m, for the measured Bode plot
segments:
  - {type: ramp, duration: 1.0, start: 0.0, end: 4.0}
  - {type: hold, duration: 1.0, value: 4.0}
  - {type: chirp, duration: 30.0, amplitude: 2.0, f0: 0.5, f1: 40.0, method: log, offset: 4.0}
  - {type: hold, duration: 0.5, value: 4.0}
  - {type: ramp, duration: 1.0, start: 4.0, end: 0.0}
  - {type: hold, duration: 0.5, value: 0.0}
