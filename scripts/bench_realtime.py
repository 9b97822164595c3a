#!/usr/bin/env python
"""Benchmark of the three-process runtime on this machine.

1. Baseline: a bare Zenoh publisher and subscriber (two processes, the same QoS as the state
   stream, a message of the same size, paced like a node) -> raw one-way latency; and a bare
   pacing loop (the nodes' wait_until, no work) -> the host's own period-error floor; and the
   fair floor of the three nodes: a three-process raw Zenoh mesh, paced like the nodes, each
   process publishing a node's message size at every tick to the other two and stamping the
   arrivals in a Python callback, with no other work.
2. The three nodes at 1 kHz (configs/smoke.yaml unless --config): loop period error (p50,
   p99, max), deadline misses, the shim's delay error (send -> release, minus the configured
   delay: our one-way overhead), and the delivered-delay error (send -> the first tick whose
   controller sees the message, minus the configured delay); each loop's work per tick and
   the cores the three loops need.
3. With --agreement: experiment 1 at 1 kHz (shortened), lock-step versus three processes:
   NRMSE between their slave positions and between their F_e.

Prints a table: a node's work per tick, our one-way overhead against the mesh's (p50 and
p99) and the raw pair's, our period error against the bare loop's; --json writes every figure. Targets: p99 period error <= 0.5 ms, p99 delivered-delay error <= 2 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from dualtele.transport.ports import free_base_port

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MSG_BYTES = 104          # a master state message (header 24 B + 10 float64)




def _stats_ms(a) -> dict:
    a = np.asarray(a, dtype=float) * 1e3
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


# ------------------------------------------------------------------ raw Zenoh baseline
def _raw_config(listen=None, connect=None):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen or []))
    c.insert_json5("connect/endpoints", json.dumps(connect or []))
    return c


def raw_sub(endpoint: str, seconds: float) -> None:
    import zenoh
    lat = []

    def cb(sample):
        now = time.monotonic_ns()
        sent = int.from_bytes(sample.payload.to_bytes()[:8], "little")
        lat.append(now - sent)
    s = zenoh.open(_raw_config(listen=[endpoint]))
    try:
        sub = s.declare_subscriber("bench/raw", cb)
        print("ready", flush=True)
        time.sleep(seconds)
        sub.undeclare()
    finally:
        s.close()
    a = np.asarray(lat[len(lat) // 10:], dtype=float) / 1e9     # skip the connection's first tenth
    print(json.dumps({"n": len(lat), "latency_ms": _stats_ms(a)}), flush=True)


def raw_pub(endpoint: str, seconds: float, rate: float) -> None:
    import zenoh

    from dualtele.runtime.realtime import wait_until
    s = zenoh.open(_raw_config(connect=[endpoint]))
    try:
        pub = s.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.DROP,
                                  priority=zenoh.Priority.REAL_TIME, express=False,
                                  reliability=zenoh.Reliability.BEST_EFFORT)
        time.sleep(0.5)
        period = int(1e9 / rate)
        t0 = time.monotonic_ns()
        pad = bytes(MSG_BYTES - 8)
        for k in range(int(seconds * rate)):
            wait_until(t0 + k * period)
            pub.put(time.monotonic_ns().to_bytes(8, "little") + pad)
        time.sleep(0.2)
    finally:
        s.close()


def baseline(seconds: float, rate: float) -> dict:
    ep = f"tcp/127.0.0.1:{free_base_port(1)}"
    me = [sys.executable, __file__]
    sub = subprocess.Popen(me + ["--_raw-sub", ep, str(seconds + 2.5)], stdout=subprocess.PIPE, text=True,
                           start_new_session=True)
    pub = None
    try:
        assert sub.stdout.readline().strip() == "ready"
        pub = subprocess.Popen(me + ["--_raw-pub", ep, str(seconds), str(rate)], start_new_session=True)
        pub.wait(timeout=seconds + 30)
        out, _ = sub.communicate(timeout=seconds + 30)
        return json.loads(out.strip().splitlines()[-1])
    finally:
        for p in (pub, sub):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, 9)
                p.wait()


# ------------------------------------------------------------------ three-process mesh baseline
def mesh_node(me: int, base_port: int, epoch_ns: int, seconds: float, rate: float) -> None:
    """One of three processes paced like a node (the same `wait_until` on the same absolute
    deadlines), publishing a message of a node's size at every tick to the other two and
    stamping every arrival in a Python callback; no other work. Prints its one-way latencies."""
    import zenoh

    from dualtele.runtime.pacing import lower_timer_slack, wait_until
    lower_timer_slack()
    lat = []
    mono = time.monotonic_ns

    def cb(sample):
        now = mono()
        lat.append(now - int.from_bytes(sample.payload.to_bytes()[:8], "little"))
    c = _raw_config(listen=[f"tcp/127.0.0.1:{base_port + me}"],
                    connect=[f"tcp/127.0.0.1:{base_port + j}" for j in range(me)])
    s = zenoh.open(c)
    try:
        pub = s.declare_publisher(f"bench/mesh/{me}", congestion_control=zenoh.CongestionControl.DROP,
                                  priority=zenoh.Priority.REAL_TIME, express=False,
                                  reliability=zenoh.Reliability.BEST_EFFORT)
        subs = [s.declare_subscriber(f"bench/mesh/{j}", cb) for j in range(3) if j != me]
        period = int(round(1e9 / rate))
        pad = bytes(MSG_BYTES - 8)
        for k in range(int(seconds * rate)):
            wait_until(epoch_ns + k * period)
            pub.put(mono().to_bytes(8, "little") + pad)
        time.sleep(0.2)
        for sub in subs:
            sub.undeclare()
    finally:
        s.close()
    skip = int(0.5 * rate) * 2                 # the first half second: links settling
    print(json.dumps({"n": len(lat), "lat_s": [x / 1e9 for x in lat[skip:]]}), flush=True)


def mesh(seconds: float, rate: float) -> dict:
    """The fair floor of the three nodes' one-way latency: the same topology, QoS, message
    size, pacing and receive path (a Python callback), without the nodes' work."""
    base = free_base_port(3)
    epoch = time.monotonic_ns() + int(3e9)     # the three processes' t = 0, after their sessions open
    me = [sys.executable, __file__, "--_mesh-node"]
    procs = [subprocess.Popen(me + [str(i), str(base), str(epoch), str(seconds), str(rate)], stdout=subprocess.PIPE,
                              text=True, start_new_session=True) for i in range(3)]
    try:
        outs = [json.loads(p.communicate(timeout=seconds + 60)[0].strip().splitlines()[-1]) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, 9)
                p.wait()
    lat = np.concatenate([np.asarray(o["lat_s"]) for o in outs])
    return {"n": int(sum(o["n"] for o in outs)), "latency_ms": _stats_ms(lat)}


# ------------------------------------------------------------------ bare pacing baseline
def bare_loop(rate: float, seconds: float) -> dict:
    """The host's own timing floor: the nodes' pacing (`wait_until`) with no work, no Zenoh
    and no other process of ours. No loop of ours can be steadier than this."""
    from dualtele.runtime.realtime import wait_until
    Ts = int(round(1e9 / rate))
    n = int(seconds * rate)
    starts = np.zeros(n, dtype=np.int64)
    epoch = time.monotonic_ns() + Ts
    for k in range(n):
        wait_until(epoch + k * Ts)
        starts[k] = time.monotonic_ns()
    late = starts - (epoch + np.arange(n, dtype=np.int64) * Ts)
    return {"n": n, "period_error_ms": _stats_ms(np.abs(np.diff(starts) - Ts) / 1e9),
            "late_by_a_period": int(np.sum(late > Ts))}


# ------------------------------------------------------------------ three nodes
def three_nodes(config: Path, overrides: list[str], out: Path, echo=None, rt_priority: int = 0) -> dict:
    from dualtele.runtime.launcher import Launcher
    sid = f"bench-{uuid.uuid4().hex[:8]}"
    over = [f"transport.session_id={sid}", f"transport.base_port={free_base_port()}", "output.figures=false"] + overrides
    extra = ["--rt-priority", str(rt_priority)] if rt_priority else []
    with Launcher(config, out, over, echo=echo or (lambda s: None), extra_args=extra) as la:
        la.start_all()
        codes = la.wait(timeout=600)
        if la.running():
            la.stop()
    if any(c != 0 for c in codes.values()):
        raise SystemExit(f"a node failed: {codes}")
    return {n: json.loads((out / f"{n}.stats.json").read_text()) for n in ("m1", "m2", "slave")}


def timing_figures(stats: dict) -> dict:
    res = {"nodes": {}, "channels": {}}
    for n, s in stats.items():
        t = s["timing"]
        pe = t["period_error_s"]
        res["nodes"][n] = {"period_error_ms": {k: pe[k] * 1e3 for k in ("p50", "p99", "max")},
                           "work_ms": {k: t["work_s"][k] * 1e3 for k in ("p50", "p99")},
                           "deadline_misses": t["deadline_misses"], "ticks": s["ticks"]}
        for ch, c in s["channels"].items():
            res["channels"][ch] = {
                "configured_ms": c["configured_s"] * 1e3,
                "shim_error_ms": {k: c["error"][k] * 1e3 for k in ("min", "p50", "p99", "max")},
                "delivered_error_ms": {k: c["delivered_error"][k] * 1e3 for k in ("min", "p50", "p99", "max")},
                "accepted": c["accepted"], "received": c["received"], "drops": c["drops"]}
    return res


# ------------------------------------------------------------------ agreement
def agreement(duration: float, out: Path, rt_priority: int = 0) -> dict:
    from dualtele.config import load_config
    from dualtele.io.timeseries import read_timeseries, vec
    from dualtele.runtime.lockstep import run
    from dualtele.runtime.report import nrmse_between
    cfg_path = ROOT / "configs" / "paper" / "exp1_1khz.yaml"
    over = [f"timing.duration={duration}"]
    cfg = load_config(cfg_path, over)
    ls = run(cfg)
    three_nodes(cfg_path, over, out, rt_priority=rt_priority)
    rt = read_timeseries(out / "slave.csv")
    lsd = ls.data["slave"]
    res = {"config": str(cfg_path.relative_to(ROOT)), "duration_s": duration}
    for name in ("x", "F_e"):
        res[f"nrmse_{name}"] = nrmse_between(vec(rt, name), vec(lsd, name))
    return res


# ------------------------------------------------------------------ Rerun logging cost
def rerun_cost(rate: float, duration: float) -> dict:
    """The three nodes with --rerun off and --rerun save (scripts/bench_rerun.py): the logger's
    own cost per tick and the loops' work, lateness and deadline misses in both runs."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import bench_rerun
    b = bench_rerun.bench_realtime(duration=duration, Ts=1 / rate)
    print()
    bench_rerun._print_realtime(b)
    return b


def _args():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "smoke.yaml")
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz]")
    ap.add_argument("--duration", type=float, default=10.0, help="three-node run length [s]")
    ap.add_argument("--raw-seconds", type=float, default=5.0)
    ap.add_argument("--agreement", action="store_true", help="also compare with the lock-step runner (exp1, 1 kHz)")
    ap.add_argument("--agreement-duration", type=float, default=10.0)
    ap.add_argument("--agreement-runs", type=int, default=1, help="repeat the agreement run this many times")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the node loops (0: normal)")
    ap.add_argument("--json", type=Path, help="write all figures here")
    ap.add_argument("--rerun", action="store_true", help="also measure the Rerun logging cost (off vs save)")
    ap.add_argument("--_raw-sub", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--_raw-pub", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--_mesh-node", nargs=5, help=argparse.SUPPRESS)
    return ap.parse_args()


def baselines(a) -> dict:
    """The raw pair, the three-process mesh and the bare pacing loop, printed."""
    raw = baseline(a.raw_seconds, a.rate)
    r = raw["latency_ms"]
    print(f"raw Zenoh one-way latency ({raw['n']} msgs at {a.rate:g} Hz, {MSG_BYTES} B): "
          f"p50 {r['p50']:.3f} ms, p99 {r['p99']:.3f} ms, max {r['max']:.2f} ms")
    msh = mesh(a.raw_seconds, a.rate)
    m = msh["latency_ms"]
    print(f"three-process raw Zenoh mesh ({msh['n']} msgs, each process {MSG_BYTES} B at {a.rate:g} Hz to the other "
          f"two, paced like the nodes): p50 {m['p50']:.3f} ms, p99 {m['p99']:.3f} ms, max {m['max']:.2f} ms")
    bare = bare_loop(a.rate, a.raw_seconds)
    b = bare["period_error_ms"]
    print(f"bare pacing loop ({bare['n']} ticks at {a.rate:g} Hz, no work): period error p50 {b['p50']:.3f} ms, "
          f"p99 {b['p99']:.3f} ms, max {b['max']:.2f} ms; {bare['late_by_a_period']} ticks late by over a period")
    return {"raw": raw, "mesh": msh, "bare_loop": bare}


def print_nodes(a, fig: dict) -> dict:
    """The three nodes' table; returns the worst figures over nodes and channels."""
    print(f"\nthree nodes at {a.rate:g} Hz for {a.duration:g} s ({a.config.name}, "
          f"{'SCHED_FIFO ' + str(a.rt_priority) if a.rt_priority else 'normal priority'}):")
    print(f"  {'node':6s} {'period error p50':>17s} {'p99':>8s} {'max':>8s}  {'work p50':>9s} {'p99':>7s}"
          f"  misses / ticks")
    for n, v in fig["nodes"].items():
        pe, w = v["period_error_ms"], v["work_ms"]
        print(f"  {n:6s} {pe['p50']:14.3f} ms {pe['p99']:8.3f} {pe['max']:8.2f}  {w['p50']:6.3f} ms {w['p99']:7.3f}"
              f"  {v['deadline_misses']} / {v['ticks']}")
    # the loops' own demand: wall time from a tick's start to its end (preemption included),
    # summed over the three nodes, as a share of the period times the machine's cores
    demand = sum(v["work_ms"]["p50"] for v in fig["nodes"].values()) * a.rate / 1e3
    fig["loop_demand_cores"] = demand
    print(f"  loop work of the three nodes at p50: {demand:.2f} cores of {os.cpu_count()} "
          f"(Zenoh's threads and the spin before each deadline come on top)")
    print(f"  {'channel':10s} {'d':>6s} {'shim err p50':>13s} {'p99':>7s} {'max':>7s} {'delivered err p50':>18s} {'p99':>7s} {'max':>7s}")
    for ch, c in sorted(fig["channels"].items()):
        s, d = c["shim_error_ms"], c["delivered_error_ms"]
        print(f"  {ch:10s} {c['configured_ms']:4.0f}ms {s['p50']:10.3f} ms {s['p99']:7.3f} {s['max']:7.2f} "
              f"{d['p50']:15.3f} ms {d['p99']:7.3f} {d['max']:7.2f}")
    nodes, chans = fig["nodes"].values(), fig["channels"].values()
    return {
        "period_error_p50_ms": max(v["period_error_ms"]["p50"] for v in nodes),
        "period_error_p99_ms": max(v["period_error_ms"]["p99"] for v in nodes),
        "period_error_max_ms": max(v["period_error_ms"]["max"] for v in nodes),
        "deadline_misses": sum(v["deadline_misses"] for v in nodes),
        "ticks": sum(v["ticks"] for v in nodes),
        "work_p50_us": max(v["work_ms"]["p50"] for v in nodes) * 1e3,
        "work_p99_us": max(v["work_ms"]["p99"] for v in nodes) * 1e3,
        "delivered_error_p99_ms": max(c["delivered_error_ms"]["p99"] for c in chans),
        "shim_error_p50_ms": float(np.median([c["shim_error_ms"]["p50"] for c in chans])),
        "shim_error_p99_ms": max(c["shim_error_ms"]["p99"] for c in chans),
    }


def ratios(base: dict, worst: dict) -> dict:
    """Our figures over the baselines' measured in the same run (nan where a baseline is 0)."""
    def over(x, y):
        return x / y if y > 0 else float("nan")
    r, m, b = base["raw"]["latency_ms"], base["mesh"]["latency_ms"], base["bare_loop"]["period_error_ms"]
    return {"raw_p50": over(worst["shim_error_p50_ms"], r["p50"]), "raw_p99": over(worst["shim_error_p99_ms"], r["p99"]),
            "mesh_p50": over(worst["shim_error_p50_ms"], m["p50"]),
            "mesh_p99": over(worst["shim_error_p99_ms"], m["p99"]),
            "bare_p99": over(worst["period_error_p99_ms"], b["p99"])}


def print_ratios(base: dict, worst: dict, q: dict) -> None:
    m, b = base["mesh"]["latency_ms"], base["bare_loop"]["period_error_ms"]
    print(f"period error p99 of the worst node = {q['bare_p99']:.2f} x the bare pacing loop's p99 ({b['p99']:.3f} ms)")
    print(f"\nworst over nodes/channels: period error p99 {worst['period_error_p99_ms']:.3f} ms "
          f"(target <= 0.5), delivered-delay error p99 {worst['delivered_error_p99_ms']:.3f} ms (target <= 2)")
    print(f"our one-way overhead (send stamp -> receipt, incl. the tick's compute before the put): "
          f"p50 {worst['shim_error_p50_ms']:.3f} ms = {q['raw_p50']:.2f} x raw Zenoh p50; "
          f"p99 {worst['shim_error_p99_ms']:.3f} ms = {q['raw_p99']:.2f} x raw p99")
    print(f"against the three-process mesh: p50 {q['mesh_p50']:.2f} x its p50 ({m['p50']:.3f} ms); "
          f"p99 {q['mesh_p99']:.2f} x its p99 ({m['p99']:.3f} ms)")


def agreements(a, tmp: Path) -> list[dict]:
    ags = []
    for i in range(a.agreement_runs if a.agreement else 0):
        ag = agreement(a.agreement_duration, tmp / f"agree{i}", a.rt_priority)
        print(f"\nagreement with the lock-step runner ({ag['config']}, {ag['duration_s']:g} s), run {i + 1}: "
              f"NRMSE x_s {ag['nrmse_x'] * 100:.3f} %, F_e {ag['nrmse_F_e'] * 100:.3f} % (target <= 1 %)")
        ags.append(ag)
    return ags


AGREEMENT_RUNS = 5                  # issue 19: the twin agreement stays <= 1 % in 5 of 5 runs


def print_targets(a, worst: dict, q: dict, ags: list[dict]) -> None:
    """Issue 19's rows this script owns, then the earlier targets: each figure of this run
    against its target (ratios to baselines measured in the same run)."""
    w50, w99, ticks = worst["work_p50_us"], worst["work_p99_us"], worst["ticks"]
    rows = [("a node's work per tick, p50 / p99 (worst node)", f"{w50:.0f} / {w99:.0f} us", "<= 20 / 100 us",
             w50 <= 20 and w99 <= 100),
            ("shim one-way error p99 / mesh p99", f"{q['mesh_p99']:.2f}x", "<= 1.5x", q["mesh_p99"] <= 1.5),
            ("one-way overhead p50 / mesh p50", f"{q['mesh_p50']:.2f}x", "<= 1.2x", q["mesh_p50"] <= 1.2)]
    if ags:
        worst_ag = max(max(g["nrmse_x"], g["nrmse_F_e"]) for g in ags)
        ok = sum(max(g["nrmse_x"], g["nrmse_F_e"]) <= 0.01 for g in ags)
        short = "" if len(ags) >= AGREEMENT_RUNS else f", fewer than {AGREEMENT_RUNS} runs"
        rows.append((f"1 kHz twin agreement ({'SCHED_FIFO' if a.rt_priority else 'normal priority'}), worst NRMSE",
                     f"{100 * worst_ag:.2f}% ({ok} of {len(ags)} <= 1%{short})", f"<= 1% in {AGREEMENT_RUNS} of "
                     f"{AGREEMENT_RUNS}", ok == len(ags) and len(ags) >= AGREEMENT_RUNS))
    else:
        rows.append(("1 kHz twin agreement", "not measured", f"<= 1% in {AGREEMENT_RUNS} of {AGREEMENT_RUNS}", None))
    other = [("p99 period error / bare loop's p99", f"{q['bare_p99']:.2f}x", "<= 1.5x", q["bare_p99"] <= 1.5),
             ("deadline misses (three nodes)", f"{100 * worst['deadline_misses'] / ticks:.2f}%", "<= 1%",
              worst["deadline_misses"] / ticks <= 0.01),
             ("one-way overhead p50 / raw Zenoh p50 (two processes)", f"{q['raw_p50']:.2f}x", "-", None)]
    prio = "SCHED_FIFO" if a.rt_priority else "normal priority"
    for title, block in ((f"issue 19 targets ({prio}, load average %.2f %.2f %.2f)" % os.getloadavg(), rows),
                         (f"earlier targets ({prio})", other)):
        print(f"\n{title}:")
        for what, got, target, met in block:
            verdict = "" if met is None else ("met" if met else "NOT met")
            print(f"  {what:52s} {got:>26s}  target {target:18s} {verdict}")
    if not ags:
        print(f"  (the twin agreement: --agreement --agreement-runs {AGREEMENT_RUNS}; the lock-step rows: "
              "bench_sim.py; the sweeps: bench_sweep.py; the cold compile: bench_kernels.py)")
    else:
        print("  (the lock-step rows: bench_sim.py; the sweeps: bench_sweep.py; the cold compile: bench_kernels.py)")


def main() -> None:
    a = _args()
    if a._raw_sub:
        return raw_sub(a._raw_sub[0], float(a._raw_sub[1]))
    if a._raw_pub:
        return raw_pub(a._raw_pub[0], float(a._raw_pub[1]), float(a._raw_pub[2]))
    if a._mesh_node:
        i, base, epoch, secs, rate = a._mesh_node
        return mesh_node(int(i), int(base), int(epoch), float(secs), float(rate))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    base = baselines(a)
    with tempfile.TemporaryDirectory(prefix="dualtele-bench-") as tmp:
        stats = three_nodes(a.config, [f"timing.Ts={1 / a.rate}", f"timing.duration={a.duration}"], Path(tmp) / "rt",
                            rt_priority=a.rt_priority)
        fig = timing_figures(stats)
        worst = print_nodes(a, fig)
        q = ratios(base, worst)
        print_ratios(base, worst, q)
        ags = agreements(a, Path(tmp))
        print_targets(a, worst, q, ags)
    result = {**base, "three_nodes": fig, "worst": worst, "ratios": q, "rate_hz": a.rate, "duration_s": a.duration,
              "rt_priority": a.rt_priority, "load_average": os.getloadavg()[0]}
    if ags:
        result["agreement"] = ags
    if a.rerun:
        result["rerun"] = rerun_cost(a.rate, a.duration)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if a.json:
        a.json.write_text(json.dumps(result, indent=1) + "\n")

if __name__ == "__main__":
    main()
