# The position-position example scheme (pp.py beside this file, docs/extending.md) on a short
# two-operator task: `dualtele run examples/pp/pp.yaml --out runs/pp`, and
# `dualtele compare examples/pp/pp.yaml --schemes paper,examples/pp/pp.py --out runs/pp-vs-paper`.
name: pp
description: position-position bilateral scheme, 4 s at 100 Hz, soft attached environment
scheme: pp.py                 # a file relative to this config
schemes:
  pp: {K: 200.0, B: 5.0}
  slave_pd: {K: 1000.0, B: 60.0}
timing:
  Ts: 0.01
  duration: 4.0
alpha: 0.7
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
transport:
  session_id: pp
  base_port: 7491
  start_timeout: 20.0
