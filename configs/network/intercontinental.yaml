# A slowly drifting intercontinental delay, 3 minutes. The one-way delay follows a SYNTHETIC
# trace (intercontinental_trace.csv: no measurement, made from a formula for this example):
#   d(t) = 80 ms + 10 ms sin(2 pi t / 180 s) + 25 ms smoothstep((t - 90 s) / 30 s)
# sampled every 2 s, i.e. a slow diurnal-like drift plus a route change that adds 25 ms over
# half a minute; on top, 1.5 ms normal jitter, in order (TCP-like fifo), 0.1 % loss. The
# same trace on every channel and direction, each with its own random draws.
# See docs/network.md for how to use a measured trace instead (same CSV columns).
name: net-intercontinental
description: exp1-like task over a drifting 80-105 ms one-way delay (synthetic trace), 180 s
timing: {Ts: 0.01, duration: 180.0, substeps: 10, seed: 1}
alpha: 0.5
delays: {d1: 0.08, d2: 0.08, d3: 0.08}
network:
  all:
    delay:
      profile: {kind: csv, path: intercontinental_trace.csv, time_column: t, column: delay}
      jitter: 0.0015
      distribution: normal
    loss: {p: 0.001}
m1:
  impedance: {M: 0.1, B: 0.1, K: 0.1}
  noise: {position: 1.0e-5, velocity: 1.0e-4, acc_cutoff: 3.0}
  observer: {q_dF: 3.0, r_x: 1.0e-10, r_v: 1.0e-8}
  operator:
    M_h: 3.0
    B_h: 30.0
    K_h: 100.0
    rest:
      x: {kind: sine, amplitude: 0.03, freq: 0.05, t0: 2.0, ramp: 10.0}
m2:
  impedance: {M: 0.1, B: 0.1, K: 0.1}
  noise: {position: 1.0e-5, velocity: 1.0e-4, acc_cutoff: 3.0}
  observer: {q_dF: 3.0, r_x: 1.0e-10, r_v: 1.0e-8}
  operator:
    M_h: 3.0
    B_h: 30.0
    K_h: 100.0
    force:
      y: {kind: step, t0: 60.0, t1: 120.0, before: 0.0, after: 3.0}
slave:
  impedance: {M: 100.0, B: 200.0, K: 250.0}
  K_slid: 10.0
  phi: 20.0
env: {kind: attached, M_e: 5.0, B_e: 10.0, K_e: 100.0}
