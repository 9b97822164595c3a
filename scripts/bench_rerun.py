#!/usr/bin/env python
"""What Rerun logging costs a 1 kHz loop, in the lock-step runner and in the three-process system.

    python scripts/bench_rerun.py [--lockstep] [--realtime] [--duration S] [--Ts S] [--json FILE]

Logger alone: a lock-step run's rows replayed into the logger (`save`), three nodes a tick:
wall and CPU time per tick, per-call percentiles, file sizes.

Lock-step: the same short experiment without an observer (= mode off) and with the Rerun
logger in `save` mode (`plots` and `all` signal sets); per tick of the three nodes it reports
the time spent inside the logger (`on_row`, including the staggered `send_columns` batches),
the wall-time difference of the whole run, and the .rrd sizes.

Three processes: `dualtele launch` of the smoke experiment at 1/Ts Hz with `--rerun off` and
`--rerun save`; per node it reports the logger's own cost per tick (`<node>.rerun.json`) and the
loop's work per tick, lateness and deadline misses (`<node>.stats.json`) in both runs.

`bench_lockstep()` and `bench_realtime()` return plain dicts, for the other benchmark scripts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dualtele.transport.ports import free_base_port

ROOT = Path(__file__).resolve().parents[1]
NODES = ("m1", "m2", "slave")


def _load() -> str:
    try:
        return "load average %.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        return "load average n/a"


def bench_lockstep(duration: float = 5.0, Ts: float = 0.001, signals=("plots", "all"), repeats: int = 1) -> dict:
    from dualtele.config import build_config
    from dualtele.runtime.lockstep import run
    from dualtele.viz.rerun_log import make_logger, node_columns

    base = {"name": "bench-rerun", "timing": {"Ts": Ts, "duration": duration},
            "delays": {"d1": 0.05, "d2": 0.02, "d3": 0.01},
            "m1": {"operator": {"force": {"x": {"kind": "sine", "amplitude": 1.0, "freq": 0.5}}}},
            "output": {"figures": False}}
    out: dict = {"Ts_s": Ts, "duration_s": duration, "conditions": _load(), "variants": {}}
    with tempfile.TemporaryDirectory(prefix="bench-rerun-") as tmp:
        for variant in ("off", *signals):
            best = None
            for rep in range(repeats):
                cfg = build_config({**base, "rerun": {"mode": "off" if variant == "off" else "save",
                                                      "signals": "plots" if variant == "off" else variant}})
                d = Path(tmp) / f"{variant}-{rep}"
                lg = make_logger(cfg, d)
                # open the streams first, as the node processes do (node_logger): the first
                # stream of a process starts the Rerun SDK (~0.3 s once), a start-up cost
                # that would otherwise be spread over the ticks of a short run
                startup = None
                if lg is not None:
                    t_open = time.perf_counter()
                    for n in NODES:
                        lg.prepare(n, node_columns(n))
                    startup = time.perf_counter() - t_open
                t0 = time.perf_counter()
                res = run(cfg, d, observers=[lg] if lg else ())
                wall = time.perf_counter() - t0
                ticks = res.timing["ticks"]
                r = {"wall_s": wall, "ticks": ticks, "wall_per_tick_us": wall / ticks * 1e6, "startup_s": startup}
                if lg is not None:
                    per_node = {n: json.loads((d / f"{n}.rerun.json").read_text()) for n in NODES}
                    r["logger_per_tick_us"] = lg.send_s / ticks * 1e6          # all three nodes
                    r["logger_fraction_of_1ms_tick"] = lg.send_s / ticks / 1e-3
                    r["on_row_us"] = {n: per_node[n]["on_row_us"] for n in NODES}
                    r["series"] = {n: per_node[n]["series"] for n in NODES}
                    r["file_bytes"] = {n: per_node[n]["file_bytes"] for n in NODES}
                    r["bytes_per_second_of_run"] = sum(r["file_bytes"].values()) / duration
                if best is None or wall < best["wall_s"]:
                    best = r
            out["variants"][variant] = best
    off = out["variants"]["off"]["wall_per_tick_us"]
    for v, r in out["variants"].items():
        r["wall_overhead_per_tick_us"] = r["wall_per_tick_us"] - off
    return out


def bench_replay(duration: float = 5.0, Ts: float = 0.001,
                 variants=(("plots", "thread"), ("plots", "inline"), ("all", "thread"))) -> dict:
    """The logger alone: the rows of a lock-step run replayed into it (three on_row calls a
    tick), so the figures hold no simulation. Per tick: CPU time of the calling thread (on_row),
    and wall and CPU time of the whole process until everything is sent (close included: the
    sender thread and Rerun's own threads that encode and write the batches)."""
    import numpy as np
    from dualtele.config import build_config
    from dualtele.runtime.lockstep import run
    from dualtele.viz.rerun_log import make_logger, node_columns

    base = {"name": "bench-rerun", "timing": {"Ts": Ts, "duration": duration},
            "delays": {"d1": 0.05, "d2": 0.02, "d3": 0.01}, "output": {"figures": False}}
    data = run(build_config(base)).data
    cols = {n: node_columns(n) for n in NODES}
    rows = {n: np.stack([data[n][c] for c in cols[n].names], axis=1) for n in NODES}
    ticks = len(rows["m1"])
    out: dict = {"Ts_s": Ts, "duration_s": duration, "ticks": ticks, "conditions": _load(), "variants": {}}
    with tempfile.TemporaryDirectory(prefix="bench-rerun-replay-") as tmp:
        for signals, sender in variants:
            variant = f"{signals}/{sender}"
            cfg = build_config({**base, "rerun": {"mode": "save", "signals": signals, "sender": sender}})
            lg = make_logger(cfg, Path(tmp) / variant)
            for n in NODES:
                lg.prepare(n, cols[n])
            w0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
            for k in range(ticks):
                for n in NODES:
                    lg.on_row(n, rows[n][k], cols[n])
            c = time.thread_time() - c0          # the calling thread: on_row only
            lg.close()                            # a threaded sender may still have blocks queued
            w, p = time.perf_counter() - w0, time.process_time() - p0
            per = lg.cost[NODES[0]].merged([lg.cost[n] for n in NODES[1:]]).stats_us()
            sizes = {n: (Path(tmp) / variant / f"{n}.rrd").stat().st_size for n in NODES}
            out["variants"][variant] = {
                "series": {n: len(lg.logs[n].series) for n in NODES},
                "wall_us_per_tick": w / ticks * 1e6, "thread_cpu_us_per_tick": c / ticks * 1e6,
                "process_cpu_us_per_tick": p / ticks * 1e6,
                "on_row_us": {k: per[k] for k in ("p50", "p99", "max")},
                "file_bytes": sizes, "bytes_per_second_of_run": sum(sizes.values()) / duration}
    return out


def _print_replay(b: dict) -> None:
    print(f"logger alone (lock-step rows replayed, 3 nodes a tick), Ts = {b['Ts_s'] * 1e3:g} ms, "
          f"{b['duration_s']:g} s ({b['conditions']})")
    for v, r in b["variants"].items():
        o = r["on_row_us"]
        print(f"  {v:12s}: per tick wall {r['wall_us_per_tick']:6.1f} us, calling-thread CPU "
              f"{r['thread_cpu_us_per_tick']:6.1f} us, process CPU {r['process_cpu_us_per_tick']:6.1f} us "
              f"({100 * r['process_cpu_us_per_tick'] * 1e-6 / b['Ts_s']:.1f}% of a tick); on_row p50 {o['p50']:.1f} "
              f"p99 {o['p99']:.0f} max {o['max']:.0f} us; {sum(r['file_bytes'].values()) / 1e6:.2f} MB "
              f"({r['bytes_per_second_of_run'] / 1e3:.0f} kB/s)")


def _launch(out: Path, Ts: float, duration: float, mode: str, base_port: int, extra=()) -> int:
    cmd = [sys.executable, "-c", "import sys; from dualtele.cli import main; sys.exit(main())",
           "launch", str(ROOT / "configs" / "smoke.yaml"), "--out", str(out), "--rerun", mode,
           "--set", f"timing.Ts={Ts}", "--set", f"timing.duration={duration}",
           "--set", f"transport.session_id=bench-rerun-{mode}-{os.getpid()}",
           "--set", f"transport.base_port={base_port}", "--set", "output.figures=false"]
    for o in extra:
        cmd += ["--set", o]
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                          timeout=duration * 4 + 120).returncode




def bench_realtime(duration: float = 5.0, Ts: float = 0.001) -> dict:
    out: dict = {"Ts_s": Ts, "duration_s": duration, "conditions": _load(), "runs": {}}
    with tempfile.TemporaryDirectory(prefix="bench-rerun-rt-") as tmp:
        for run_name, mode, extra in (("off", "off", ()), ("save", "save", ("rerun.sender=thread",)),
                                      ("save, inline sender", "save", ("rerun.sender=inline",))):
            d = Path(tmp) / run_name.replace(",", "").replace(" ", "-")
            rc = _launch(d, Ts, duration, mode, free_base_port(), extra)
            r: dict = {"exit": rc, "nodes": {}}
            for n in NODES:
                sp = d / f"{n}.stats.json"
                if not sp.exists():
                    continue
                st = json.loads(sp.read_text())
                tm = st["timing"]
                nr = {"work_us": {k: tm["work_s"][k] * 1e6 for k in ("mean", "p50", "p99", "max")},
                      "lateness_p99_us": tm["lateness_s"]["p99"] * 1e6,
                      "deadline_misses": tm["deadline_misses"], "ticks": st["ticks"]}
                rj = d / f"{n}.rerun.json"
                if rj.exists():
                    rr = json.loads(rj.read_text())
                    nr["logger_on_row_us"] = rr["on_row_us"]
                    nr["logger_fraction_of_tick"] = rr["on_row_us"]["mean"] * 1e-6 / Ts
                    nr["file_bytes"] = rr["file_bytes"]
                    nr["series"] = rr["series"]
                    nr["sender_thread_cpu_us_per_tick"] = rr["sender_thread_cpu_s"] / max(1, st["ticks"]) * 1e6
                r["nodes"][n] = nr
            out["runs"][run_name] = r
    return out


def _print_lockstep(b: dict) -> None:
    print(f"lock-step, Ts = {b['Ts_s'] * 1e3:g} ms, {b['duration_s']:g} s ({b['conditions']})")
    for v, r in b["variants"].items():
        line = f"  {v:5s}: {r['wall_per_tick_us']:7.1f} us wall/tick (+{r['wall_overhead_per_tick_us']:6.1f})"
        if r.get("startup_s") is not None:
            line += f", streams opened before the run in {r['startup_s'] * 1e3:.0f} ms"
        if "logger_per_tick_us" in r:
            line += (f", logger {r['logger_per_tick_us']:6.1f} us/tick for 3 nodes "
                     f"({100 * r['logger_fraction_of_1ms_tick']:.1f}% of 1 ms), "
                     f"p99 on_row {max(x['p99'] for x in r['on_row_us'].values()):.0f} us, "
                     f"max {max(x['max'] for x in r['on_row_us'].values()):.0f} us, "
                     f"files {sum(r['file_bytes'].values()) / 1e6:.2f} MB "
                     f"({r['bytes_per_second_of_run'] / 1e3:.0f} kB/s of run)")
        print(line)
    off = b["variants"].get("off")
    if off:
        for v, r in b["variants"].items():
            if v != "off":
                frac = r["wall_overhead_per_tick_us"] / off["wall_per_tick_us"]
                print(f"  target: {v} costs the whole run {100 * frac:.0f}% of the off tick "
                      f"(target <= 10% of the tick): {'met' if frac <= 0.10 else 'NOT met'}")


def _print_realtime(b: dict) -> None:
    print(f"three processes, Ts = {b['Ts_s'] * 1e3:g} ms, {b['duration_s']:g} s ({b['conditions']})")
    for mode, r in b["runs"].items():
        print(f"  --rerun {mode} (exit {r['exit']})")
        for n, nr in r["nodes"].items():
            w = nr["work_us"]
            line = (f"    {n:5s}: work/tick mean {w['mean']:6.1f} p50 {w['p50']:6.1f} p99 {w['p99']:7.1f} us, "
                    f"lateness p99 {nr['lateness_p99_us']:7.1f} us, misses {nr['deadline_misses']}")
            if "logger_on_row_us" in nr:
                c = nr["logger_on_row_us"]
                line += (f"; logger mean {c['mean']:5.1f} us ({100 * nr['logger_fraction_of_tick']:.1f}% of a tick), "
                         f"p99 {c['p99']:.0f}, max {c['max']:.0f} us, sender thread CPU "
                         f"{nr['sender_thread_cpu_us_per_tick']:.1f} us/tick, {nr['file_bytes'] / 1e6:.2f} MB")
            print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--Ts", type=float, default=0.001)
    ap.add_argument("--repeats", type=int, default=1, help="lock-step: best of n")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures to this file")
    a = ap.parse_args()
    if not (a.lockstep or a.realtime):
        a.lockstep = a.realtime = True
    res = {}
    if a.lockstep:
        res["replay"] = bench_replay(a.duration, a.Ts)
        _print_replay(res["replay"])
        res["lockstep"] = bench_lockstep(a.duration, a.Ts, repeats=a.repeats)
        _print_lockstep(res["lockstep"])
    if a.realtime:
        res["realtime"] = bench_realtime(a.duration, a.Ts)
        _print_realtime(res["realtime"])
    if a.json:
        a.json.write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
