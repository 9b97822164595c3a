# Experiment 1 of the paper (section 5.3): equal delays of 400 ms on all three channels,
# a heavy, stiff environment attached to the slave (eq. 2). 1 kHz variant (the paper ran at 100 Hz).
name: exp1_1khz
description: >
  alpha = 0.5, d1 = d2 = d3 = 0.4 s, M_e = 5 kg, B_e = 10 N s/m, K_e = 100 N/m.
  Operator 1 moves its hand along x and back; operator 2 pushes along y and lets go.
timing: {Ts: 0.001, duration: 25.0, substeps: 1, seed: 1}
alpha: 0.5
delays: {d1: 0.4, d2: 0.4, d3: 0.4}
m1:
  impedance: {M: 0.1, B: 0.1, K: 0.1}
  noise: {position: 1.0e-5, velocity: 1.0e-4, acc_cutoff: 3.0}
  observer: {q_dF: 3.0, r_x: 1.0e-10, r_v: 1.0e-8}
  operator:
    M_h: 3.0
    B_h: 30.0
    K_h: 100.0
    rest:
      x: {kind: waypoints, points: [[2, 0.0], [6, 0.04], [12, 0.04], [16, 0.0]]}
m2:
  impedance: {M: 0.1, B: 0.1, K: 0.1}
  noise: {position: 1.0e-5, velocity: 1.0e-4, acc_cutoff: 3.0}
  observer: {q_dF: 3.0, r_x: 1.0e-10, r_v: 1.0e-8}
  operator:
    M_h: 3.0
    B_h: 30.0
    K_h: 100.0
    force:
      y: {kind: step, t0: 8.0, t1: 18.0, before: 0.0, after: 3.0}
slave:
  impedance: {M: 100.0, B: 200.0, K: 250.0}
  K_slid: 10.0
  phi: 20.0
env: {kind: attached, M_e: 5.0, B_e: 10.0, K_e: 100.0}
