# The paper's measurement-error rejection test (Sec. V-B2, Fig. "noise_s"): zero torque
# reference, and a 0.0005 rad step error added to the spring-deflection measurement theta_s
# from 1 s to 5 s. DFM-based control follows the false deflection (a real torque of about
# K_s * 0.0005 = 2.5 N m appears at the output); TFOB rejects it, better as omega_Q rises.
#
# The error is injected the way the paper did it: in the controller, on the measurement the
# control law sees (`inject`), so the test runs unchanged on the hardware and on the simulator.
# The safety supervisor and the recording keep the raw measurement; the daemon refuses an
# injection above 0.25 x limits.deflection_max. (The simulator's own SensorBias fault, in
# sim/faults.py, corrupts the simulated sensor instead; it is the tool for simulator-only tests.)
# `sea report` gives the steady-state torque during the error (segment 1) and the RMSE.
name: measstep
description: zero reference; +0.0005 rad error on the spring measurement from 1 s to 5 s
segments:
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: hold, duration: 4.0, value: 0.0}
  - {type: hold, duration: 2.0, value: 0.0}
inject:
  theta_s:
    - {type: hold, duration: 1.0, value: 0.0}
    - {type: step, duration: 4.0, value: 0.0005}
