# A lossy link with bursts: Gilbert-Elliott loss (bursts of ~4 messages lost in nine of ten,
# entered about every 50 messages) and 0.5 % random loss in the good state (~7 % lost in all), 100 ms
# with 3 ms normal jitter, in order (fifo). The body is experiment 1's; see docs/network.md.
name: net-bursty
description: exp1 over a bursty lossy link (Gilbert-Elliott p_gb 0.02, p_bg 0.25, loss_bad 0.9)
timing: {Ts: 0.01, duration: 25.0, substeps: 10, seed: 1}
alpha: 0.5
delays: {d1: 0.1, d2: 0.1, d3: 0.1}
network:
  all:
    delay: {jitter: 0.003, distribution: normal}
    loss:
      burst: {p_gb: 0.02, p_bg: 0.25, loss_good: 0.005, loss_bad: 0.9}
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
