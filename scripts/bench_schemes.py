#!/usr/bin/env python
"""Each control scheme's per-tick cost (docs/schemes.md), against the paper's scheme measured
in the same run: the lock-step real-time factor of experiment 1 at 100 Hz and 1 kHz, and at
1 kHz the three node ticks (the compiled laws) and the whole three NodeLoop.step, with the
fast-tick budget (issue 9: <= 50 us for the three nodes and robots; a node's work <= 60 us).

    python scripts/bench_schemes.py [--schemes paper,direct,wave,tdpa] [--duration S] [--repeats N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import bench_sim  # noqa: E402

BUDGET_WHOLE_US = 50.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--schemes", default="paper,direct,wave,tdpa")
    ap.add_argument("--duration", type=float, default=10.0, help="length of the real-time-factor runs [s]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    schemes = [s.strip() for s in a.schemes.split(",") if s.strip()]
    if "paper" not in schemes:
        schemes.insert(0, "paper")                 # the baseline of the ratios
    try:
        load = "load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        load = "load average n/a"
    print(f"bench_schemes: {os.cpu_count()} cores, {load}")
    out: dict = {}
    for s in schemes:                              # warm every scheme's kernels (compile once, not timed)
        bench_sim.rtf("exp1_1khz", 0.5, 1, [f"scheme={s}"])
    for s in schemes:
        sets = [f"scheme={s}"]
        r100 = bench_sim.rtf("exp1", a.duration, a.repeats, sets)
        r1k = bench_sim.rtf("exp1_1khz", a.duration, a.repeats, sets)
        parts = bench_sim.split(overrides=sets)
        out[s] = {"rtf_100hz": r100, "rtf_1khz": r1k, "split_1khz": parts}
    base = out["paper"]
    print(f"  {'scheme':7s} {'100 Hz x RT':>11s} {'1 kHz x RT':>10s} {'us/tick 1k':>10s} {'3 ticks us':>10s} "
          f"{'ratio':>6s} {'3 steps us':>10s} {'ratio':>6s}  budget (3 steps <= {BUDGET_WHOLE_US:g} us)")
    for s, r in out.items():
        ticks = r["split_1khz"]["3 node ticks (kernels: terms, observer, law)"]
        whole = r["split_1khz"]["whole: 3 NodeLoop.step"]
        bt = base["split_1khz"]["3 node ticks (kernels: terms, observer, law)"]
        bw = base["split_1khz"]["whole: 3 NodeLoop.step"]
        print(f"  {s:7s} {r['rtf_100hz']['real_time_factor']:11.1f} {r['rtf_1khz']['real_time_factor']:10.1f} "
              f"{r['rtf_1khz']['us_per_tick']:10.1f} {ticks:10.2f} {ticks / bt:6.2f} {whole:10.2f} {whole / bw:6.2f}  "
              f"{'met' if whole <= BUDGET_WHOLE_US else 'NOT met'}")
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
