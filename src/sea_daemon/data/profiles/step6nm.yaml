# The paper's step experiment: 6 N m reference from 1 s to 6 s (Sec. V-B, Fig. "time").
name: step6nm
description: 6 N m step from 1 s to 6 s, then 2 s at zero
segments:
  - {type: hold, duration: 1.0, value: 0.0}
  - {type: step, duration: 5.0, value: 6.0}
  - {type: hold, duration: 2.0, value: 0.0}
