"""Benchmark: sweep throughput of the batched runner against the process pool, and the
sampled-loop eigensolver.

1. The grid of issue 11: experiment 1 at 100 Hz, d1 = 0.1:0.7:0.2, K_e = 50, 150, 300 (12
   points), each point what `dualtele sweep` runs: a 10 s scenario run plus its free-response
   runs. Points per second of
   * the process pool (`--backend processes`: a spawn pool, one worker per core, every run on
     its own), as a sweep uses it: the workers are started for the sweep (the baseline);
   * the batched runner (the default backend) in a process that has run a sweep before
     ("warm": its modules imported, its compiled loop loaded), and in a fresh process
     ("cold": the interpreter's imports of the batch and the kernels' load from the on-disk
     cache included; the cache itself is filled beforehand);
   * the batched runner on one thread, and as one batched process per core (spawned for the
     sweep, half the points each): the threads-or-processes choice.
2. A larger grid (7 x 7 points) for the throughput once fixed costs are spread out.
3. Issue 19's two other sweeps, each timed on the process pool (the baseline) and the batched
   runner (warm) in the same run: a scheme sweep (scheme = paper, direct, wave, tdpa x d1 = 0.1:0.6:0.1,
   24 points, experiment 1) and a configs/network/wifi.yaml sweep (d = 0.02:0.05:0.01 x the
   pareto-normal jitter 4, 8, 12 ms: 12 points), 10 s scenarios like the grid's. Each says which
   backend ran its points (the rows' `backend`): a point the batch's pool ran does not count as
   batched, and a target is met only when the batch ran every point.
4. The sampled-loop eigensolve: states and seconds at 100 Hz and 1 kHz, and the dense/sparse
   ratio at a size where both are practical.

Every figure is the best of `--repeat` runs (the machine is shared); ratios are against the
pool measured in the same run. It ends with issue 19's rows (the 49-point grid, the scheme and
the wifi sweeps: >= 50x, >= 20x, >= 20x the pool). Each part can be skipped (--no-grid, --no-big,
--no-schemes, --no-wifi, --no-eigen). Hold /tmp/dualtele-heavy.lock:
    flock /tmp/dualtele-heavy.lock python scripts/bench_sweep.py
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from dualtele.entry import one_blas_thread

one_blas_thread()        # as the `dualtele` command does, before numpy loads (the pool's workers inherit it)

ROOT = Path(__file__).resolve().parents[1]
EXP1 = ROOT / "configs" / "paper" / "exp1.yaml"
WIFI = ROOT / "configs" / "network" / "wifi.yaml"
GRID = ("d1=0.1:0.7:0.2", "env.K_e=50,150,300")
BIG_GRID = ("d1=0.1:0.7:0.1", "env.K_e=50,100,150,200,250,300,350")
SCHEME_GRID = ("scheme=paper,direct,wave,tdpa", "d1=0.1:0.6:0.1")                   # 4 schemes x 6 delays
WIFI_GRID = ("d=0.02:0.05:0.01", "network.all.delay.jitter=0.004,0.008,0.012")     # 4 delays x 3 jitters
# issue 19's sweep rows: (row, the ratio to the pool it asks for)
TARGETS = {"big": ("49-point grid (exp1, d1 x K_e)", 50.0),
           "schemes": ("scheme sweep (4 schemes x 6 delays, exp1)", 20.0),
           "wifi": ("configs/network/wifi.yaml sweep (4 delays x 3 jitters)", 20.0)}


NOT_RESULTS = ("wall_s", "backend")       # what differs between backends by design: not a result


def _results(rows) -> list:
    """The rows without the columns that say how they were run, in a fixed order."""
    return sorted(({k: v for k, v in r.items() if k not in NOT_RESULTS} for r in rows), key=str)


def tasks(grid=GRID, config: Path = EXP1):
    """The points `dualtele sweep CONFIG --set timing.duration=10 --vary ...` runs."""
    from dualtele.analysis.grid import parse_vary
    from dualtele.analysis.sweep import Sweep
    from dualtele.config import base_dir_of, load_config, to_plain
    cfg = load_config(config, ["timing.duration=10"])
    sw = Sweep(to_plain(cfg), [parse_vary(v) for v in grid], Path(tempfile.mkdtemp()), str(config), base_dir_of(cfg))
    return [sw.task(v) for v in sw.points]


def ran_on(rows) -> Counter:
    """How many points each backend ran: a row the batched runner made says "batch"; the
    others came from a process (the pool's, or the batch's pool for what it does not cover)."""
    return Counter(r.get("backend") or "processes" for r in rows)


def timed(backend, ts) -> tuple[float, list]:
    """Wall time of a backend over the tasks, and their rows (failures raise)."""
    t0 = time.perf_counter()
    try:
        rows = [r for _, r in backend.run(ts)]
    finally:
        backend.close()
    dt = time.perf_counter() - t0
    bad = [r for r in rows if isinstance(r, BaseException)]
    if bad:
        raise RuntimeError(f"{len(bad)} points failed: {bad[0]!r}")
    return dt, rows


def half(args) -> int:
    """One batched process per core: its share of the points on one thread."""
    from dualtele.analysis.backends import Batched
    part, n_parts, grid = args
    ts = tasks(grid)[part::n_parts]
    timed(Batched(1), ts)
    return len(ts)


def per_core_processes(workers: int, grid=GRID) -> float:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as ex:
        list(ex.map(half, [(i, workers, grid) for i in range(workers)]))
    return time.perf_counter() - t0


COLD = """
import time, sys
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
from scripts.bench_sweep import tasks, timed
from dualtele.analysis.backends import Batched
ts = tasks()
t1 = time.perf_counter()
dt, rows = timed(Batched({workers}), ts)
print(dt, time.perf_counter() - t0)
"""


def cold(workers: int) -> tuple[float, float]:
    """(backend seconds, whole fresh process's seconds from its first import)."""
    out = subprocess.run([sys.executable, "-c", COLD.format(root=str(ROOT), workers=workers)],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout.split()
    return float(out[0]), float(out[1])


def best(fn, n: int):
    vals = [fn() for _ in range(n)]
    return min(vals, key=lambda v: v[0] if isinstance(v, tuple) else v)


def compare(grid, config: Path, workers: int, repeat: int) -> dict:
    """A sweep timed on the process pool and the batched runner (warm) in this run."""
    from dualtele.analysis.backends import Batched, ProcessPool
    ts = tasks(grid, config)
    timed(Batched(workers), ts[:1])                      # imports and kernels loaded: "warm", as the grid's
    t_pool, rows_pool = best(lambda: timed(ProcessPool(workers), ts), repeat)
    t_batch, rows_batch = best(lambda: timed(Batched(workers), ts), repeat)
    on = ran_on(rows_batch)
    return {"n": len(ts), "pool_s": t_pool, "batch_s": t_batch, "ratio": t_pool / t_batch,
            "same": _results(rows_pool) == _results(rows_batch), "ran_on": dict(on),
            "all_batched": on.get("batch", 0) == len(ts), "pool_ran_on": dict(ran_on(rows_pool))}


def print_compare(label: str, grid, config: Path, r: dict) -> None:
    n = r["n"]
    print(f"{label}: {config.relative_to(ROOT)}, --vary {' --vary '.join(grid)} ({n} points, 10 s scenario + free "
          "response), load average %.2f %.2f %.2f" % os.getloadavg())
    print(f"  process pool (baseline)     {r['pool_s']:7.3f} s {n / r['pool_s']:7.1f} points/s   1.0x")
    print(f"  batched, warm               {r['batch_s']:7.3f} s {n / r['batch_s']:7.1f} points/s  {r['ratio']:5.1f}x")
    on = ", ".join(f"{k} {v}" for k, v in sorted(r["ran_on"].items()))
    print(f"  rows equal to the pool's (all but {', '.join(NOT_RESULTS)}): {r['same']}; the batched backend's points "
          f"ran on: {on}" + ("" if r["all_batched"] else " (NOT all batched: the ratio is not the batch's alone)"))


def print_targets(got: dict) -> None:
    """Issue 19's sweep rows: the ratio measured in this run against its target."""
    print("issue 19 targets (batched sweep / process pool, same run; load average %.2f %.2f %.2f):" % os.getloadavg())
    for key, (row, target) in TARGETS.items():
        r = got.get(key)
        if r is None:
            print(f"  {row:58s} {'not measured (skipped)':>24s}  target >= {target:g}x")
            continue
        met = r["ratio"] >= target and r["all_batched"] and r["same"]
        why = "" if r["all_batched"] and r["same"] else (" (some points ran on the pool)" if not r["all_batched"]
                                                          else " (rows differ from the pool's)")
        print(f"  {row:58s} {r['ratio']:6.1f}x ({r['n'] / r['batch_s']:6.1f} vs {r['n'] / r['pool_s']:5.1f} points/s)"
              f"  target >= {target:g}x  {'met' if met else 'NOT met'}{why}")


def eigen_times() -> list[tuple[str, int, str, float, float]]:
    from dualtele.analysis import sampled_spectrum as SS
    from dualtele.config import load_config
    out = []
    cases = [("exp1, 100 Hz", "exp1.yaml", []),
             ("exp1, 500 Hz", "exp1.yaml", ["timing.Ts=0.002", "timing.substeps=2"]),
             ("exp1, 1 kHz", "exp1_1khz.yaml", []),
             ("exp1, 1 kHz, d = 0.5 s", "exp1_1khz.yaml", ["delays.d1=0.5", "delays.d2=0.5", "delays.d3=0.5"])]
    for label, f, ov in cases:
        cfg = load_config(ROOT / "configs" / "paper" / f, ov)
        solvers = ["sparse", "dense"] if label == "exp1, 500 Hz" else ["sparse"]
        for so in solvers:
            r = SS.analyse_sampled(cfg, solver=so)
            out.append((label, r.states, so, r.build_s + r.solve_s, r.margin))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (the best is shown)")
    ap.add_argument("--no-grid", action="store_true", help="skip the 12-point grid (and its cold/thread variants)")
    ap.add_argument("--no-big", action="store_true", help="skip the larger grid")
    ap.add_argument("--no-schemes", action="store_true", help="skip the scheme sweep")
    ap.add_argument("--no-wifi", action="store_true", help="skip the configs/network/wifi.yaml sweep")
    ap.add_argument("--no-eigen", action="store_true", help="skip the eigensolver timings")
    a = ap.parse_args()
    w = a.workers
    subprocess.run([sys.executable, "-c", "from scripts.bench_sweep import tasks, timed\n"
                    "from dualtele.analysis.backends import Batched\ntimed(Batched(), tasks()[:1])"],
                   check=True, cwd=ROOT)                 # fill the kernels' on-disk cache (compiles once)
    got: dict = {}
    if not a.no_grid:
        grid_12(w, a.repeat)
    if not a.no_big:
        got["big"] = big_grid(w, a.repeat)
    if not a.no_schemes:
        got["schemes"] = compare(SCHEME_GRID, EXP1, w, a.repeat)
        print_compare("scheme sweep", SCHEME_GRID, EXP1, got["schemes"])
    if not a.no_wifi:
        got["wifi"] = compare(WIFI_GRID, WIFI, w, a.repeat)
        print_compare("wifi sweep", WIFI_GRID, WIFI, got["wifi"])
    if not a.no_eigen:
        print_eigen()
    print_targets(got)


def grid_12(w: int, repeat: int) -> None:
    """Issue 11's grid on the pool and every batched variant."""
    from dualtele.analysis.backends import Batched, ProcessPool
    ts = tasks()
    n = len(ts)
    t_pool, rows_pool = best(lambda: timed(ProcessPool(w), ts), repeat)
    timed(Batched(w), ts)                                # this process: imports, kernels loaded
    t_warm, rows_batch = best(lambda: timed(Batched(w), ts), repeat)
    t_cold, t_cold_all = best(lambda: cold(w), repeat)
    t_one, _ = best(lambda: timed(Batched(1), ts), repeat)
    t_procs = best(lambda: per_core_processes(w), repeat)
    same = _results(rows_pool) == _results(rows_batch)
    verdicts = {v: sum(1 for r in rows_batch if r["verdict"] == v) for v in ("stable", "unstable", "undecided")}
    print(f"grid of issue 11: {n} points (exp1, 100 Hz, 10 s scenario + free response), {w} cores, "
          f"best of {repeat}, load average %.2f %.2f %.2f" % os.getloadavg())

    def line(label, t):
        print(f"  {label:58s} {t:7.3f} s {n / t:7.1f} points/s  {t_pool / t:6.1f}x")
    line("process pool, workers spawned for the sweep (baseline)", t_pool)
    line(f"batched, {w} threads, warm process", t_warm)
    line(f"batched, {w} threads, fresh process (backend only)", t_cold)
    line(f"batched, {w} threads, fresh process (from its first import)", t_cold_all)
    line("batched, 1 thread, warm process", t_one)
    line(f"batched, {w} processes x 1 thread, spawned for the sweep", t_procs)
    on = ", ".join(f"{k} {v}" for k, v in sorted(ran_on(rows_batch).items()))
    print(f"  rows equal to the pool's (all but {', '.join(NOT_RESULTS)}): {same}; verdicts {verdicts}; "
          f"the batched backend's points ran on: {on}")


def big_grid(w: int, repeat: int) -> dict:
    """The 7 x 7 grid: the pool once, the batched runner warm (best of `repeat`), one batched process per core."""
    from dualtele.analysis.backends import Batched, ProcessPool
    big = tasks(BIG_GRID)
    n = len(big)
    timed(Batched(w), big[:1])                           # warm, when the 12-point grid did not run before
    tp, rows_pool = timed(ProcessPool(w), big)
    tb, rows_batch = best(lambda: timed(Batched(w), big), repeat)
    tq = per_core_processes(w, BIG_GRID)
    on = ran_on(rows_batch)
    print(f"grid of {n} points (d1 = 0.1:0.7:0.1 x 7 K_e), same runs per point, load average %.2f %.2f %.2f:"
          % os.getloadavg())
    print(f"  process pool {tp:6.2f} s {n / tp:6.1f} points/s; batched {w} threads, warm {tb:6.2f} s "
          f"{n / tb:6.1f} points/s ({tp / tb:.1f}x); {w} batched processes {tq:6.2f} s ({tp / tq:.1f}x)")
    same = _results(rows_pool) == _results(rows_batch)
    print(f"  rows equal to the pool's: {same}; the batched backend's points ran on: "
          + ", ".join(f"{k} {v}" for k, v in sorted(on.items())))
    return {"n": n, "pool_s": tp, "batch_s": tb, "ratio": tp / tb, "same": same, "ran_on": dict(on),
            "all_batched": on.get("batch", 0) == n}


def print_eigen() -> None:
    print("sampled-loop eigensolve (build + solve):")
    rows = eigen_times()
    for label, N, so, t, m in rows:
        print(f"  {label:24s} {N:6d} states  {so:6s} {t:7.2f} s  margin {m:+.4f} 1/s")
    pair = {so: t for label, N, so, t, m in rows if label == "exp1, 500 Hz"}
    if len(pair) == 2:
        print(f"  dense / sparse at {[N for label, N, so, t, m in rows if label == 'exp1, 500 Hz'][0]} states: "
              f"{pair['dense'] / pair['sparse']:.1f}x")


if __name__ == "__main__":
    main()
