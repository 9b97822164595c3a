#!/usr/bin/env python
"""What compiling the per-tick kernels costs and buys: per-call cost of each kernel compiled
and as plain Python (the same source, NUMBA_DISABLE_JIT=1, in a subprocess), Pinocchio's own
evaluation of the arm terms, and the start-up of a run with a cold and a warm kernel cache.

    python scripts/bench_kernels.py [--json FILE] [--against REV [--cold-runs N]] [--no-kernels]
                                    [--edits REV [--edit-runs N]]

The baselines are measured in the same run: the uncompiled source, and one Pinocchio call.
`--against REV` also times the cold start of the code at git revision REV (its src/ and
configs/, from `git archive`), alternating with this code's, each with a fresh kernel cache:
issue 19's cold-compile row ("no worse" than the code it started from, e.g. e25840b, measured
in the same run), printed at the end as "issue 19 targets".

`--edits REV` measures issue 26's three compile rows for this code and for REV (e.g. a9bf72c,
the code before schemes became plugins), alternating, each in a copy of its tree with a fresh
cache: README command 1 on a fresh machine (`dualtele run configs/paper/exp1.yaml`, the whole
command); the next run after a code edit of one law file (nodes/master.py), as a fraction of
the cold compile; the next run after an edit of a module no kernel calls (runtime/launcher.py).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def per_call_us(fn, n: int) -> float:
    fn()
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / n / 1e3)
    return best


def kernel_costs(n: int) -> dict:
    """Per-call cost of each kernel at a state 2 s into experiment 1 at 1 kHz."""
    from dualtele.config import load_config
    from dualtele.devices import rr
    from dualtele.messages.validate import first_beyond
    from dualtele.nodes.master import master_tick
    from dualtele.nodes.slave import slave_tick
    from dualtele.runtime.lockstep import build_loops
    from dualtele.topology import NODES
    from dualtele.transport.memory import MemoryBus
    cfg = load_config(ROOT / "configs/paper/exp1_1khz.yaml", ["timing.duration=3"])
    bus = MemoryBus()
    loops = build_loops(cfg, bus.publish)
    bus.attach({x: lp.inbox for x, lp in loops.items()})
    for k in range(2000):
        for x in NODES:
            loops[x].step(k * 1_000_000)
        bus.flush()
    m, s = loops["m1"], loops["slave"]
    mc, sc = m.core, s.core
    mo, mt, so, st = m.device.observe(), m.device.truth(), s.device.observe(), s.device.truth()
    q, qd = mo[0:2].copy(), mo[2:4].copy()
    tm = np.zeros(rr.N_TERMS)
    payload = m.arrays.pub.tobytes()            # the master's last publication (header + values)
    view = np.frombuffer(payload, dtype="<f8", offset=24)
    lim = s.inbox.channels["m1"].limits
    return {
        "Pinocchio ArmModel.terms (baseline)": per_call_us(lambda: mc.arm.terms(q, qd), n),
        "rr_terms (closed form)": per_call_us(lambda: rr.rr_terms(mc.coef, q, qd, tm), n),
        "master_tick": per_call_us(lambda: master_tick(mc.P, mc.S, mc.coef, mc.T, mc.ix, mo, mt, m.row, 2.0, 1.0, False), n),
        "slave_tick": per_call_us(lambda: slave_tick(sc.P, sc.S, sc.coef, sc.T, sc.ix, so, st, s.row, 2.0, 1.0, False,
                                                     False), n),
        "device advance (master, 1 substep)": per_call_us(m.device.advance, n),
        "message check (first_beyond)": per_call_us(lambda: first_beyond(view, lim), n),
    }


def startup(cache: Path, env_extra: dict, root: Path = ROOT) -> float:
    return startup_split(cache, env_extra, root)[0]


def startup_split(cache: Path, env_extra: dict, root: Path = ROOT) -> tuple[float, float | None]:
    """(the whole `dualtele run configs/smoke.yaml` command's seconds, the seconds its
    "kernels compiled in" notice gives, None without one) of the code under `root`/src."""
    env = {**os.environ, "DUALTELE_CACHE_DIR": str(cache), **env_extra}
    if root != ROOT:
        env["PYTHONPATH"] = str(root / "src")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "dualtele", "run", str(root / "configs/smoke.yaml"), "--out", out,
                            "--overwrite", "--no-progress", "--set", "output.figures=false"], env=env, check=True,
                           capture_output=True, text=True, cwd=root)
        whole = time.perf_counter() - t0
    m = re.search(r"kernels compiled in ([0-9.]+) s", p.stdout + p.stderr)
    return whole, float(m.group(1)) if m else None


def cold_against(rev: str, runs: int) -> dict:
    """Cold starts of this code and of revision `rev`, alternating, each with a fresh cache."""
    out: dict = {"rev": rev, "now": [], "then": []}
    with tempfile.TemporaryDirectory(prefix="dualtele-cold-") as d:
        then = _tree(rev, Path(d) / "then")
        for i in range(runs):
            out["then"].append(startup_split(Path(d) / f"c-then-{i}", {}, then))
            out["now"].append(startup_split(Path(d) / f"c-now-{i}", {}))
    return out


LAW_EDIT = ("    fu0, fu1 = node_begin(p, s, coef, tm, obs)\n    r0, r1 = desired_hand_force(p, ix, row)\n",
            "    fu0, fu1 = node_begin(p, s, coef, tm, obs)\n    r0, r1 = desired_hand_force(p, ix, row)\n"
            "    r0 = r0 * g + r0 * (1.0 - g)\n")      # new code, the same numbers to rounding
IO_EDIT = "\n\ndef _bench_edit():\n    return 1\n"
IO_FILE = "src/dualtele/runtime/launcher.py"     # in a package whose every file the old cache key hashed


def _tree(rev: str | None, into: Path) -> Path:
    """src/ and configs/ of revision `rev` (None: this working tree) copied into `into`."""
    import shutil
    into.mkdir(parents=True)
    if rev is None:
        for d in ("src", "configs"):
            shutil.copytree(ROOT / d, into / d, ignore=shutil.ignore_patterns("__pycache__"))
    else:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src", "configs"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def _run_exp1(root: Path, cache: Path) -> tuple[float, float]:
    """(whole command [s], seconds compiling: 0 when nothing compiled) of README command 1."""
    env = {**os.environ, "DUALTELE_CACHE_DIR": str(cache), "PYTHONPATH": str(root / "src")}
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "dualtele", "run", str(root / "configs/paper/exp1.yaml"), "--out",
                            out, "--overwrite", "--no-progress"], env=env, check=True, capture_output=True, text=True,
                           cwd=root)
        whole = time.perf_counter() - t0
    m = re.search(r"kernels compiled in ([0-9.]+) s", p.stdout + p.stderr)
    return whole, float(m.group(1)) if m else 0.0


def edit_rows(root: Path, cache: Path) -> dict:
    """README command 1 cold, then after a law edit, then after an edit no kernel sees."""
    cold = _run_exp1(root, cache)
    law = root / "src/dualtele/nodes/master.py"
    src = law.read_text()
    if LAW_EDIT[0] not in src:
        raise SystemExit(f"bench_kernels: {law}: the law edit's anchor is not there")
    law.write_text(src.replace(LAW_EDIT[0], LAW_EDIT[1], 1))
    after_law = _run_exp1(root, cache)
    io = root / IO_FILE
    io.write_text(io.read_text() + IO_EDIT)
    after_io = _run_exp1(root, cache)
    return {"cold": cold, "law_edit": after_law, "io_edit": after_io}


def edits_against(rev: str, runs: int) -> dict:
    out: dict = {"rev": rev, "now": [], "then": []}
    with tempfile.TemporaryDirectory(prefix="dualtele-edits-") as d:
        for i in range(runs):
            out["then"].append(edit_rows(_tree(rev, Path(d) / f"then{i}"), Path(d) / f"c-then-{i}"))
            out["now"].append(edit_rows(_tree(None, Path(d) / f"now{i}"), Path(d) / f"c-now-{i}"))
    return out


def print_edit_targets(c: dict) -> None:
    """Issue 26's compile rows, this code against `rev`'s in the same session."""
    def best(side, row, i):
        return min(r[row][i] for r in c[side])
    print("issue 26 targets (load average %.2f %.2f %.2f):" % os.getloadavg())
    for side in ("now", "then"):
        for r in c[side]:
            print(f"  {side:4s} ({'this tree' if side == 'now' else c['rev']}): README command 1 cold "
                  f"{r['cold'][0]:.1f} s ({r['cold'][1]:.1f} s compiling); after a law edit {r['law_edit'][0]:.1f} s "
                  f"({r['law_edit'][1]:.1f} s compiling); after the other edit {r['io_edit'][0]:.1f} s "
                  f"({r['io_edit'][1]:.1f} s compiling)")
    cold, then = best("now", "cold", 0), best("then", "cold", 0)
    print(f"  README command 1 on a fresh machine: {cold:.1f} s (at {c['rev']} {then:.1f} s, {cold / then:.2f}x)  "
          f"target <= 20 s quiet  {'met' if cold <= 20 else 'NOT met'}")
    frac = best("now", "law_edit", 1) / best("now", "cold", 1)
    frac_then = best("then", "law_edit", 1) / best("then", "cold", 1)
    print(f"  recompile after editing one law file: {frac:.2f} of a cold compile (at {c['rev']} {frac_then:.2f})  "
          f"target <= 0.33  {'met' if frac <= 1 / 3 else 'NOT met'}")
    io_s = best("now", "io_edit", 1)
    print(f"  recompile after editing a module no kernel calls ({IO_FILE}): {io_s:.1f} s (at {c['rev']} "
          f"{best('then', 'io_edit', 1):.1f} s)  target 0 s  {'met' if io_s == 0 else 'NOT met'}")


def print_cold_targets(c: dict) -> None:
    """Issue 19's cold-compile row: this code's first run against `rev`'s, the same session."""
    def fmt(xs):
        return ", ".join(f"{w:.1f} s" + (f" ({k:.1f} s compiling)" if k is not None else "") for w, k in xs)
    now, then = min(w for w, _ in c["now"]), min(w for w, _ in c["then"])
    print("issue 19 targets (load average %.2f %.2f %.2f):" % os.getloadavg())
    print(f"  cold compile of the first `dualtele run configs/smoke.yaml`: now {fmt(c['now'])}; at {c['rev']} "
          f"{fmt(c['then'])}")
    print(f"    best now / best at {c['rev']}: {now / then:.2f}x  target <= 1x (no worse)  "
          f"{'met' if now <= then else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--no-kernels", action="store_true", help="skip the per-call costs and the cache start-ups")
    ap.add_argument("--against", metavar="REV", help="also time the cold start of git revision REV (issue 19's row)")
    ap.add_argument("--cold-runs", type=int, default=2, help="cold starts of each code with --against")
    ap.add_argument("--edits", metavar="REV", help="issue 26's compile rows, this code against git revision REV")
    ap.add_argument("--edit-runs", type=int, default=1, help="rounds of each code with --edits")
    ap.add_argument("--_plain", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._plain:                             # the subprocess with NUMBA_DISABLE_JIT=1
        print(json.dumps(kernel_costs(max(200, a.n // 50))))
        return
    print(f"bench_kernels: {os.cpu_count()} cores, load average %.2f %.2f %.2f" % os.getloadavg())
    result: dict = {}
    if not a.no_kernels:
        result = kernels_and_startup(a.n)
    if a.against:
        result["cold_against"] = c = cold_against(a.against, a.cold_runs)
        print_cold_targets(c)
    else:
        print("issue 19 targets: the cold compile is compared with an earlier revision's in the same run by "
              "--against REV (e.g. --against e25840b, the code issue 19 started from)")
    if a.edits:
        result["edits_against"] = e = edits_against(a.edits, a.edit_runs)
        print_edit_targets(e)
    else:
        print("issue 26 targets: the compile after an edit is measured against an earlier revision by --edits REV "
              "(e.g. --edits a9bf72c, the code before schemes became plugins)")
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))


def kernels_and_startup(n: int) -> dict:
    compiled = kernel_costs(n)
    p = subprocess.run([sys.executable, __file__, "--_plain", "--n", str(n)], capture_output=True, text=True,
                       env={**os.environ, "NUMBA_DISABLE_JIT": "1"}, check=True)
    plain = json.loads(p.stdout.strip().splitlines()[-1])
    base = compiled["Pinocchio ArmModel.terms (baseline)"]
    print("  per call [us] (and in Pinocchio evaluations)         compiled      plain Python   speed-up")
    for k, v in compiled.items():
        print(f"    {k:44s} {v:7.2f} ({v / base:4.2f}x)  {plain[k]:9.2f}     {plain[k] / v:6.1f}x")
    with tempfile.TemporaryDirectory() as d:
        cold = startup(Path(d) / "c", {})
        warm = startup(Path(d) / "c", {})
        nojit = startup(Path(d) / "c", {"NUMBA_DISABLE_JIT": "1"})
    print(f"  `dualtele run configs/smoke.yaml` (4 s at 100 Hz, no figures), whole command: cold kernel cache "
          f"{cold:.1f} s, warm {warm:.1f} s (compiling costs {cold - warm:.1f} s once), uncompiled {nojit:.1f} s")
    return {"compiled_us": compiled, "plain_us": plain, "startup_s": {"cold": cold, "warm": warm, "uncompiled": nojit}}


if __name__ == "__main__":
    main()
