# Run-up through primary resonance: sigma from -0.3 to 0.3 (w from 0.38 to 0.98) over
# 3000 time units (about 320 forcing periods), continuous forcing phase; then hold.
name: run_up
description: run-up through primary resonance, sigma -0.3 -> 0.3 over 3000 time units
start: {sigma: -0.3}
segments:
  - {duration: 100.0}
  - {duration: 3000.0, sigma: 0.3}
  - {duration: 100.0}
