# A jittery Wi-Fi-like link on all three channels (both directions): ~30 ms one way, a
# heavy-tailed pareto-normal jitter (netem-like) with spikes past 60 ms, 1 % random loss,
# rare duplicates, and datagram ordering (a late message is overtaken and dropped).
# The body is experiment 1's (configs/paper/exp1.yaml); see docs/network.md.
name: net-wifi
description: exp1 over a Wi-Fi-like link (30 ms + pareto-normal jitter 8 ms, 1 % loss, udp-like)
timing: {Ts: 0.01, duration: 25.0, substeps: 10, seed: 1}
alpha: 0.5
delays: {d1: 0.03, d2: 0.03, d3: 0.03}
network:
  all:
    delay: {jitter: 0.008, distribution: pareto-normal}
    loss: {p: 0.01}
    duplicate: 0.001
    ordering: udp-like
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
