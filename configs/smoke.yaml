# A few-seconds experiment for the CI smoke test of the three-process runtime
# (`dualtele launch configs/smoke.yaml --out runs/smoke`): simulated operators, an attached
# soft environment, different delays on the three channels so that each one is visible.
name: smoke
description: three processes over Zenoh on loopback, 4 s at 100 Hz
timing:
  Ts: 0.01
  duration: 4.0
alpha: 0.5
delays:
  d1: 0.05
  d2: 0.02
  d3: 0.08
m1:
  operator:
    rest:
      x: {kind: sine, amplitude: 0.01, freq: 0.5, ramp: 0.5}
m2:
  operator:
    rest:
      y: {kind: sine, amplitude: 0.01, freq: 0.3, ramp: 0.5}
env:
  kind: attached
  M_e: 1.5
  B_e: 5.0
  K_e: 5.0
limits:
  warmup: 0.5
output:
  figures: true
transport:
  session_id: smoke
  base_port: 7471
  start_timeout: 20.0
