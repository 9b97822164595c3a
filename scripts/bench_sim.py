#!/usr/bin/env python
"""Lock-step runner speed: real-time factor of experiment 1 at 100 Hz and 1 kHz, where a
tick's time goes, and what the compiled kernels buy.

    python scripts/bench_sim.py [--duration S] [--repeats N] [--no-baseline] [--no-rerun] [--json FILE]

Baselines measured in the same run: the same runs with the kernels uncompiled
(`NUMBA_DISABLE_JIT=1`, in a subprocess: the same source as plain Python, i.e. the per-tick
path as interpreted glue over tiny arrays), and one Pinocchio evaluation of an arm's
task-space terms (`ArmModel.terms`, the unit the previous version's figures were given in).
The real-time factor is simulated seconds per wall-clock second on one core (the runner is
single-threaded); compile time is excluded (the kernel cache is warmed first) and reported
separately by scripts/bench_kernels.py.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from dualtele.config import load_config  # noqa: E402
from dualtele.io.timeseries import Columns, Recorder  # noqa: E402
from dualtele.runtime.lockstep import build_loops, run  # noqa: E402
from dualtele.topology import NODES  # noqa: E402
from dualtele.transport.memory import MemoryBus  # noqa: E402

TARGETS = {"exp1": 1000.0, "exp1_1khz": 100.0}    # real-time factor (issue 19: >= 1000x at 100 Hz, >= 100x at 1 kHz)
PINOCCHIO_TARGET = 1.25                            # issue 19: a 1 kHz tick in Pinocchio evaluations, at most


def print_targets(out: dict) -> None:
    """Issue 19's rows this script owns: each figure of this run against its target. The other
    rows are printed by bench_sweep.py (sweeps), bench_realtime.py (processes, twin agreement)
    and bench_kernels.py (the cold compile)."""
    r1, r100 = out["rtf"]["exp1_1khz"], out["rtf"]["exp1"]
    base = out["split_1khz"]["baseline: one ArmModel.terms (Pinocchio)"]
    evals = r1["us_per_tick"] / base
    rows = [("lock-step exp1 1 kHz, x real time", f"{r1['real_time_factor']:.1f}x", f">= {TARGETS['exp1_1khz']:g}x",
             r1["real_time_factor"] >= TARGETS["exp1_1khz"]),
            ("lock-step exp1 1 kHz, a tick in Pinocchio evaluations", f"{evals:.2f} ({r1['us_per_tick']:.1f} / "
             f"{base:.1f} us)", f"<= {PINOCCHIO_TARGET:g}", evals <= PINOCCHIO_TARGET),
            ("lock-step exp1 100 Hz (10 substeps), x real time", f"{r100['real_time_factor']:.1f}x",
             f">= {TARGETS['exp1']:g}x", r100["real_time_factor"] >= TARGETS["exp1"])]
    print("issue 19 targets (this run, load average %.2f %.2f %.2f):" % os.getloadavg())
    for what, got, target, met in rows:
        print(f"  {what:54s} {got:>24s}  target {target:8s} {'met' if met else 'NOT met'}")


def per_call_us(fn, n: int) -> float:
    fn()
    best = float("inf")
    for _ in range(3):                      # best of three: the machine has host stalls
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / n / 1e3)
    return best


def rtf(name: str, duration: float | None, repeats: int, overrides=()) -> dict:
    sets = ["output.figures=false", *overrides] + ([f"timing.duration={duration}"] if duration else [])
    cfg = load_config(ROOT / "configs/paper" / f"{name}.yaml", sets)
    best = None
    for _ in range(repeats):
        r = run(cfg)
        t = dict(r.timing)
        if best is None or t["real_time_factor"] > best["real_time_factor"]:
            best = t
    best["us_per_tick"] = best["wall_s"] / best["ticks"] * 1e6
    best["within_limits"] = r.metrics["within_limits"]
    return best


def uncompiled(name: str, duration: float | None) -> dict:
    """The same run with NUMBA_DISABLE_JIT=1 (one repeat, in a subprocess)."""
    code = ("import json, sys; sys.path.insert(0, %r); import bench_sim; "
            "print(json.dumps(bench_sim.rtf(%r, %r, 1)))" % (str(ROOT / "scripts"), name, duration))
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def split(n: int = 3000, overrides=()) -> dict:
    """Per-tick cost of each part of the three nodes' loops at 1 kHz, 2 s into experiment 1
    (`overrides`: e.g. ["scheme=wave"])."""
    cfg = load_config(ROOT / "configs/paper/exp1_1khz.yaml", ["timing.duration=30", *overrides])
    bus = MemoryBus()
    recs = {x: Recorder(Columns.of(x, cfg.scheme), 8000) for x in NODES}
    loops = build_loops(cfg, bus.publish, recs)
    bus.attach({x: lp.inbox for x, lp in loops.items()})
    Ts = 1_000_000
    order = [loops[x] for x in NODES]
    k = 0
    for k in range(2000):                   # warm up: states, inboxes and delay lines populated
        for lp in order:
            lp.step(k * Ts)
        bus.flush()
    t = (k + 1) * Ts
    from dualtele.runtime.system import System
    sensed = {lp.node: lp.core.sense() for lp in order}

    def polls():                            # two messages into each inbox, released and admitted
        for lp in order:
            for p in lp.inbox.channels:
                ch = lp.inbox.channels[p]
                ch.state[0] = 0               # forget the newest, so the same message is admitted again
                lp.inbox.deliver(p, t - ch.line.delay_ns, lp.arrays.pub.tobytes())
            lp.inbox.poll(t)

    def pre_ticks():
        for lp in order:
            lp.core.sense()

    def node_steps():                       # the compiled step: poll, guard, law, publish block, checks
        for lp in order:
            lp.arrays.step(t, *sensed[lp.node])

    def publish():
        for lp in order:
            lp.publish(lp.node, lp.arrays.pub.tobytes(), t)
        bus._pending.clear()

    def records():
        for lp in order:
            recs[lp.node].n = 100
            recs[lp.node].append(lp.row)

    def advances():
        for lp in order:
            lp.device.advance()

    def tick_all():
        for lp in order:
            lp.step(t)
        bus._pending.clear()
    arm = loops["m1"].core.arm
    q = np.array(arm.q_home)
    parts = {
        "baseline: one ArmModel.terms (Pinocchio)": per_call_us(lambda: arm.terms(q, q * 0.1), n),
        "3 deliveries + polls (6 messages, by the facade)": per_call_us(polls, n),
        "3 device reads (pre-tick)": per_call_us(pre_ticks, n),
        "3 node steps (compiled: poll, guard, law, publish, checks)": per_call_us(node_steps, n),
        "3 publications": per_call_us(publish, n),
        "3 rows recorded": per_call_us(records, n),
        "3 device advances (kernels: plant, sensors)": per_call_us(advances, n),
    }
    parts["whole: 3 NodeLoop.step"] = per_call_us(tick_all, n)
    for lp in order:
        lp.record = None
    system = System(loops, Ts, span=1000)
    k0 = [k + 1]

    def spans():                            # the fast path: 1000 ticks in one compiled call
        system.span(k0[0], k0[0] + 1000)
        k0[0] += 1000
    parts["whole, fast path: one tick of a compiled span"] = per_call_us(spans, 3) / 1000
    return parts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="shorten the runs [s] (default: full 25 s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-baseline", action="store_true", help="skip the uncompiled baseline runs")
    ap.add_argument("--no-rerun", action="store_true", help="skip the Rerun logging cost")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    try:
        load = "load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        load = "load average n/a"
    print(f"bench_sim: {os.cpu_count()} cores, {load}")
    out: dict = {"rtf": {}, "uncompiled": {}}
    rtf("exp1_1khz", 1.0, 1)                # warm the kernel cache (compile once, not timed)
    for name in ("exp1", "exp1_1khz"):
        out["rtf"][name] = r = rtf(name, a.duration, a.repeats)
        line = (f"  {name:10s}: {r['real_time_factor']:7.1f}x real time ({r['us_per_tick']:6.1f} us per tick, "
                f"{r['ticks']} ticks, within_limits={r['within_limits']}), target >= {TARGETS[name]:g}x: "
                f"{'met' if r['real_time_factor'] >= TARGETS[name] else 'NOT met'}")
        if not a.no_baseline:
            b = out["uncompiled"][name] = uncompiled(name, a.duration)
            line += f"; uncompiled {b['real_time_factor']:.2f}x -> compiled is {r['real_time_factor'] / b['real_time_factor']:.1f}x faster"
        print(line)
    parts = out["split_1khz"] = split()
    base = parts["baseline: one ArmModel.terms (Pinocchio)"]
    print("  per-tick cost at 1 kHz (experiment 1), in microseconds and in Pinocchio evaluations:")
    for k, v in parts.items():
        print(f"    {k:48s} {v:7.2f} us  {v / base:5.2f}x")
    summed = sum(v for k, v in parts.items() if not k.startswith(("baseline", "whole", "3 deliveries")))
    print(f"    {'sum of the parts':48s} {summed:7.2f} us (the rest of the whole: the loop's own bookkeeping)")
    if not a.no_rerun:
        try:
            import bench_rerun
            b = bench_rerun.bench_lockstep(duration=2.0)
            out["rerun"] = b
            bench_rerun._print_lockstep(b)
        except Exception as e:       # the Rerun part is optional here; say why it is missing
            print(f"  rerun cost: not measured ({type(e).__name__}: {e})")
    print_targets(out)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
