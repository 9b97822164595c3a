#!/usr/bin/env python
"""Lock-step runner speed: real-time factor of experiment 1 at 100 Hz and 1 kHz, and the cost
of one tick split into dynamics, observers, controllers, bus and output.

    python scripts/bench_sim.py [--duration S] [--repeats N] [--no-rerun] [--json FILE]

Every cost is printed in microseconds and as a ratio to a baseline measured in the same run:
one Pinocchio evaluation of an arm's task-space terms (`ArmModel.terms`), the irreducible unit
of work the runner repeats several times a tick. The real-time factor is simulated seconds per
wall-clock second on one core (the runner is single-threaded).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from dualtele.config import load_config  # noqa: E402
from dualtele.control.master import master_step  # noqa: E402
from dualtele.control.slave import Reference, slave_step  # noqa: E402
from dualtele.estimation.kalman import observer_step  # noqa: E402
from dualtele.messages.codec import encode  # noqa: E402
from dualtele.messages.types import NODES  # noqa: E402
from dualtele.runtime.lockstep import build_nodes, make_inbox, run  # noqa: E402
from dualtele.transport.memory import MemoryBus  # noqa: E402


def per_call_us(fn, n: int) -> float:
    fn()
    best = float("inf")
    for _ in range(3):                      # best of three: the machine has host stalls
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / n / 1e3)
    return best


def split(cfg, n: int = 3000) -> dict:
    """Per-tick cost of each part, measured on a warmed-up system (2 s into experiment 1)."""
    devs, nodes = build_nodes(cfg)
    inboxes = {k: make_inbox(cfg, k) for k in NODES}
    bus = MemoryBus(inboxes)
    Ts_ns = int(cfg.timing.Ts * 1e9)
    # warm up: 2 s of the real loop, so states, inboxes and delay lines are populated
    for k in range(int(2.0 / cfg.timing.Ts)):
        peers = {x: inboxes[x].poll(k * Ts_ns) for x in NODES}
        for x in NODES:
            bus.publish(x, encode(nodes[x].tick(k * Ts_ns, peers[x], None)), k * Ts_ns)
        for d in devs.values():
            d.advance()
    t_now = int(2.0 / cfg.timing.Ts) * Ts_ns
    m1, sl = nodes["m1"], nodes["slave"]
    obs = devs["m1"].observe()
    terms_m = m1.arm.terms(obs.q, obs.qd)
    sobs = devs["slave"].observe()
    terms_s = sl.arm.terms(sobs.q, sobs.qd)
    z = np.zeros(2)
    ref = Reference(z, z, z, z, z, z)
    peers = {x: inboxes[x].poll(t_now) for x in NODES}
    msgs = {x: nodes[x].tick(t_now, peers[x], None) for x in NODES}
    row = {x: np.zeros(len(nodes[x].columns)) for x in NODES}
    fresh = {x: make_inbox(cfg, x) for x in NODES}
    fresh_bus = MemoryBus(fresh)
    clock = [t_now]

    def bus_tick():
        clock[0] += Ts_ns
        for x in NODES:
            fresh_bus.publish(x, encode(msgs[x]), clock[0])
        for x in NODES:
            fresh[x].poll(clock[0])

    parts = {
        "baseline: one ArmModel.terms": per_call_us(lambda: m1.arm.terms(obs.q, obs.qd), n),
        "dynamics (3 devices advance)": per_call_us(lambda: [d.advance() for d in devs.values()], n // 3),
        "model terms in the 3 nodes": 3 * per_call_us(lambda: m1.arm.terms(obs.q, obs.qd), n),
        "observers (3 steps)": 3 * per_call_us(
            lambda: observer_step(m1.obs_model, m1.obs_state, z, obs.x, obs.xd), n),
        "controllers (2 masters + slave)": 2 * per_call_us(
            lambda: master_step(m1.params, terms_m, obs.x, obs.xd, z, z), n) + per_call_us(
            lambda: slave_step(sl.params, sl.ctl, terms_s, sobs.x, sobs.xd, z, ref), n),
        "bus (3 encode+publish, 3 polls+decode)": per_call_us(bus_tick, n),
        "output (3 rows filled)": sum(
            per_call_us(lambda x=x: nodes[x].tick(t_now, peers[x], row[x]), n // 3)
            - per_call_us(lambda x=x: nodes[x].tick(t_now, peers[x], None), n // 3) for x in NODES),
        "node ticks without output (3)": sum(
            per_call_us(lambda x=x: nodes[x].tick(t_now, peers[x], None), n // 3) for x in NODES),
    }
    return parts


def rtf(path: Path, duration: float | None, repeats: int) -> dict:
    sets = ["output.figures=false"] + ([f"timing.duration={duration}"] if duration else [])
    cfg = load_config(path, sets)
    best = None
    for _ in range(repeats):
        r = run(cfg)
        t = r.timing
        if best is None or t["real_time_factor"] > best["real_time_factor"]:
            best = t
    best["us_per_tick"] = best["wall_s"] / best["ticks"] * 1e6
    best["stable"] = r.metrics["stable"]
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="shorten the runs [s] (default: full 25 s)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-rerun", action="store_true", help="skip the Rerun logging cost")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    try:
        load = "load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        load = "load average n/a"
    print(f"bench_sim: {os.cpu_count()} cores, {load}")
    out = {"rtf": {}, "split_1khz": {}}
    for name in ("exp1", "exp1_1khz"):
        out["rtf"][name] = r = rtf(ROOT / "configs/paper" / f"{name}.yaml", a.duration, a.repeats)
        print(f"  {name:10s}: {r['real_time_factor']:6.2f}x real time ({r['us_per_tick']:.0f} us per tick, "
              f"{r['ticks']} ticks, stable={r['stable']})")
    cfg = load_config(ROOT / "configs/paper/exp1_1khz.yaml")
    parts = split(cfg)
    base = parts["baseline: one ArmModel.terms"]
    total = sum(v for k, v in parts.items() if not k.startswith("baseline") and k != "node ticks without output (3)")
    print("  per-tick cost at 1 kHz (experiment 1), as microseconds and as multiples of the baseline:")
    for k, v in parts.items():
        print(f"    {k:42s} {v:8.1f} us  {v / base:6.1f}x")
    tick = out["rtf"]["exp1_1khz"]["us_per_tick"]
    print(f"    {'sum of the parts above (without baseline)':42s} {total:8.1f} us; whole tick {tick:.1f} us "
          f"-> target 20x real time needs <= 50 us: {tick / 50:.1f}x over")
    out["split_1khz"] = parts
    if not a.no_rerun:
        try:
            import bench_rerun
            b = bench_rerun.bench_lockstep(duration=2.0)
            out["rerun"] = b
            bench_rerun._print_lockstep(b)
        except Exception as e:       # the Rerun part is optional here; say why it is missing
            print(f"  rerun cost: not measured ({type(e).__name__}: {e})")
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
