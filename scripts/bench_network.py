#!/usr/bin/env python
"""What a channel model costs per message at 1 kHz: a message's whole receive path
(`Inbox.deliver` then the `poll` that releases, checks and records it) with a plain constant
delay (`delays` alone: the baseline, measured in the same run) against the same path with
channel models (jitter, loss, duplication, fifo and udp-like, a delay trace), and the model
kernel alone. The target: a model adds at most 2 µs per message.

    python scripts/bench_network.py [--n 200000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXP1 = ROOT / "configs" / "paper" / "exp1_1khz.yaml"
MS = 1_000_000

CASES = {
    "constant (baseline)": [],
    "normal jitter + Bernoulli loss, fifo": ["network.all.delay.jitter=0.005", "network.all.loss.p=0.01"],
    "pareto-normal + Gilbert-Elliott + dup, udp-like": [
        "network.all.delay.jitter=0.005", "network.all.delay.distribution=pareto-normal",
        "network.all.loss.burst={p_gb: 0.01, p_bg: 0.3}", "network.all.duplicate=0.01", "network.all.ordering=udp-like"],
    "waypoint trace + jitter, fifo": [
        "network.all.delay.profile={kind: waypoints, points: [[0, 0.1], [100, 0.3], [200, 0.2], [300, 0.5]]}",
        "network.all.delay.jitter=0.002"],
}


def messages(n: int):
    from dualtele.messages.codec import encode
    from dualtele.topology import payload_size
    vals = np.zeros(payload_size("m1"))
    return [encode("m1", k, k * MS, vals) for k in range(1, n + 1)]


def path_ns(over: list[str], msgs: list[bytes]) -> float:
    """ns per message of deliver + poll, one message per 1 ms tick (best of three passes)."""
    from dualtele.config import load_config
    from dualtele.runtime.loop import make_inbox
    cfg = load_config(EXP1, over)
    best = float("inf")
    for _ in range(3):
        box = make_inbox(cfg, "slave")
        box.warm_up()
        deliver, poll = box.deliver, box.poll
        t0 = time.perf_counter_ns()
        for k, m in enumerate(msgs, start=1):
            t = k * MS
            deliver("m1", t, m)
            poll(t)
        best = min(best, (time.perf_counter_ns() - t0) / len(msgs))
    return best


def kernel_ns(over: list[str], msgs: list[bytes]) -> float:
    from dualtele.config import load_config
    from dualtele.network.model import decide_message, link_model
    m = link_model(load_config(EXP1, over), "m1", "slave")
    st = m.new_state()
    decide_message(m.P, st, msgs[0], 0)
    t0 = time.perf_counter_ns()
    for k, b in enumerate(msgs, start=1):
        decide_message(m.P, st, b, k * MS)
    return (time.perf_counter_ns() - t0) / len(msgs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200_000, help="messages per case")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    msgs = messages(a.n)
    base = path_ns([], msgs)
    res = {"messages": a.n, "baseline_ns": base, "cases": {}}
    print(f"{'case':50s} {'path ns/msg':>12s} {'added ns':>9s} {'ratio':>6s} {'kernel ns':>10s}")
    for name, over in CASES.items():
        p = base if not over else path_ns(over, msgs)
        k = kernel_ns(over, msgs) if over else float("nan")
        res["cases"][name] = {"path_ns": p, "added_ns": p - base, "ratio": p / base, "kernel_ns": k}
        print(f"{name:50s} {p:12.0f} {p - base:9.0f} {p / base:6.2f} {k:10.0f}")
    worst = max(c["added_ns"] for c in res["cases"].values())
    print(f"largest cost a model adds: {worst / 1e3:.2f} µs per message (target: at most 2 µs)")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
