# Abrupt load change at resonance: the dynamic load f doubles (0.2 -> 0.4) at t = 600 and the
# static load f0 rises 0.215 -> 0.3 with it; back to the baseline at t = 1200.
name: load_step
description: dynamic and static load step at resonance (f 0.2 -> 0.4, f0 0.215 -> 0.3)
start: {sigma: 0.0, f: 0.2, f0: 0.215}
segments:
  - {duration: 600.0}
  - {duration: 600.0, f: 0.4, f0: 0.3, shape: step}
  - {duration: 600.0, f: 0.2, f0: 0.215, shape: step}
