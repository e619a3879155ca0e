# The paper's frequency-domain tracking test (Sec. V-C, Fig. "freq_r"): 3 N m sines at several
# frequencies, tracking and estimation RMSE per frequency. The paper gives the amplitude but not
# the frequencies; we chose 0.2, 0.5, 1, 2, 5 and 10 Hz (below, around and above the 5 Hz omega_Q
# of TFOB-PD, well under the ~20 Hz force-loop resonance of the cPEA), each for at least three
# periods and 3 s, with 1 s at zero between them so every sine starts from rest.
# Zero offset on purpose: the torque crosses zero, where the simulated mechanical offset flips.
# `sea report` prints one row per sine: tracking RMSE, each estimator's RMSE, gain and phase.
name: sine3nm
description: 3 N m sines at 0.2, 0.5, 1, 2, 5 and 10 Hz, 1 s at zero between them
segments:
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 15.0, amplitude: 3.0, frequency: 0.2}
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 6.0, amplitude: 3.0, frequency: 0.5}
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 4.0, amplitude: 3.0, frequency: 1.0}
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 3.0, amplitude: 3.0, frequency: 2.0}
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 3.0, amplitude: 3.0, frequency: 5.0}
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: sine, duration: 3.0, amplitude: 3.0, frequency: 10.0}
  - {type: hold, duration: 1.0, value: 0.0}
