# Experiment 2 of the paper (section 5.3): unequal delays, a soft environment. 100 Hz.
name: exp2_soft
description: >
  alpha = 0.5, d1 = 0.4 s, d2 = 0.2 s, d3 = 0.5 s, M_e = 1.5 kg, B_e = 5 N s/m, K_e = 5 N/m.
  Operator 1 moves its hand along x and back; operator 2 pushes along y and lets go.
timing: {Ts: 0.01, duration: 25.0, substeps: 10, seed: 1}
alpha: 0.5
delays: {d1: 0.4, d2: 0.2, d3: 0.5}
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
env: {kind: attached, M_e: 1.5, B_e: 5.0, K_e: 5.0}
