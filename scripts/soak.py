#!/usr/bin/env python
"""Soak test (not in CI): the three nodes over Zenoh for a long run, reporting per process the
memory and its growth, deadline misses, dropped/lost messages and safety episodes.

    python scripts/soak.py                          # 10 minutes at 1 kHz
    python scripts/soak.py --rate 100 --minutes 60  # an hour at 100 Hz
    python scripts/soak.py --minutes 3 --out /tmp/soak

Memory, sampled every few seconds from /proc: VmRSS (all resident pages, the shared library
code and data included: the same ~250 MB for any run), RssAnon (the process's private memory)
and Pss (its proportional share: a library page shared by the three nodes counts a third).
Growth is measured from the end of the run's first minute (t = 60 s on the nodes' clock;
imports, buffers and Zenoh's pools are in place by then) to its end, in MB and in % of the
size at one minute. Nothing in a node grows with the run by design (the rows stream to disk,
the loop's timing and the channels' statistics are fixed-size summaries), so the growth is
reported as measured, with no correction.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_MB, TARGET_GROWTH = 150.0, 0.01       # issue 12: per node, growth after the first minute


def memory(pid: int) -> dict | None:
    """VmRSS, RssAnon and Pss of a process [MB] (None once it is gone)."""
    out = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(("VmRSS:", "RssAnon:")):
                out[line.split(":")[0]] = int(line.split()[1]) / 1024
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                out["Pss"] = int(line.split()[1]) / 1024
    except (OSError, ValueError):
        return None
    return out if "VmRSS" in out else None


def growth(samples: list[tuple[float, dict]], key: str, from_s: float) -> dict:
    after = [(t, m[key]) for t, m in samples if t >= from_s and key in m]
    if len(after) < 2:
        return {"at_1min": None, "end": None, "peak": None, "mb": None, "pct": None}
    (t0, m0), (t1, m1) = after[0], after[-1]
    return {"at_1min": m0, "end": m1, "peak": max(m[key] for _, m in samples if key in m),
            "mb": m1 - m0, "pct": 100 * (m1 - m0) / m0, "span_min": (t1 - t0) / 60}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="tick rate [Hz] (timing.Ts = 1 / rate)")
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "smoke.yaml")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default: a fresh temporary one)")
    ap.add_argument("--sample", type=float, default=5.0, help="memory sampling period [s]")
    ap.add_argument("--base-port", type=int, default=None, help="default: a free one")
    a = ap.parse_args()

    from dualtele.runtime.launcher import CLI_OF, Launcher, describe_exit
    from dualtele.transport.ports import free_base_port
    out = a.out or Path(tempfile.mkdtemp(prefix="dualtele-soak-"))
    dur = a.minutes * 60
    overrides = [f"timing.Ts={1 / a.rate:g}", f"timing.duration={dur}", "output.figures=false",
                 f"transport.session_id=soak-{uuid.uuid4().hex[:8]}",
                 f"transport.base_port={a.base_port or free_base_port()}", "transport.start_timeout=60"]
    samples: dict[str, list[tuple[float, dict]]] = {}
    print(f"soak: {a.minutes:g} min at {a.rate:g} Hz into {out}", flush=True)
    t0 = time.monotonic()
    with Launcher(a.config, out, overrides, echo=lambda s: print(s, flush=True)) as la:
        la.start_all()
        pids = {n: p.pid for n, p in la.procs.items()}
        while la.running() and time.monotonic() - t0 < dur + 120:
            now = time.monotonic()
            for n, pid in pids.items():
                m = memory(pid)
                if m is not None:
                    samples.setdefault(n, []).append((now, m))
            time.sleep(a.sample)
        codes = la.wait(timeout=30)
    (out / "soak-samples.json").write_text(json.dumps(samples) + "\n")     # host monotonic time [s], MB
    report = {"minutes": a.minutes, "rate_hz": a.rate, "out": str(out), "nodes": {}}
    for n in ("m1", "m2", "slave"):
        st = json.loads((out / f"{n}.stats.json").read_text())
        epoch_s = st["start"]["epoch_mono_ns"] / 1e9          # the run's t = 0 on this host's clock
        s = [(t - epoch_s, m) for t, m in samples.get(n, [])]
        g = {k: growth(s, k, 60.0) for k in ("VmRSS", "RssAnon", "Pss")}
        chans = st["channels"]
        report["nodes"][n] = {
            "exit": describe_exit(codes.get(n)),
            "ticks": st["ticks"], "ticks_planned": st["ticks_planned"], "ticks_skipped": st.get("ticks_skipped", 0),
            "memory_mb": g,
            "deadline_misses": st["timing"]["deadline_misses"],
            "lateness_p99_ms": st["timing"]["lateness_s"].get("p99", 0) * 1e3,
            "lateness_max_ms": st["timing"]["lateness_s"].get("max", 0) * 1e3,
            "dropped_invalid": st["safety"]["dropped"],
            "received": {k: c["received"] for k, c in chans.items()},
            "publish_errors": st["bus"]["publish_errors"], "published": st["bus"]["published"],
            "safe_episodes": st["safety"]["episodes"], "safe_ticks": st["safety"]["safe_ticks"],
        }
    pub = {n: report["nodes"][n]["published"] for n in report["nodes"]}
    for n, r in report["nodes"].items():
        r["lost_in_transport"] = {k: pub[k.split("->")[0]] - v for k, v in r["received"].items()}
    print(json.dumps(report, indent=1))
    (out / "soak.json").write_text(json.dumps(report, indent=1) + "\n")

    def f(v, fmt="+.1f"):
        return "n/a" if v is None else format(v, fmt)
    for n, r in report["nodes"].items():
        v, p, pss = r["memory_mb"]["VmRSS"], r["memory_mb"]["RssAnon"], r["memory_mb"]["Pss"]
        print(f"{CLI_OF[n]:>7}: {r['exit']}; VmRSS {f(v['at_1min'], '.0f')} -> {f(v['end'], '.0f')} MB "
              f"(peak {f(v['peak'], '.0f')}), growth after 1 min {f(v['mb'])} MB ({f(v['pct'], '+.2f')} %); private {f(p['end'], '.0f')} MB "
              f"({f(p['pct'], '+.2f')} %), PSS {f(pss['end'], '.0f')} MB; misses {r['deadline_misses']} of {r['ticks']}; "
              f"lost in transport {r['lost_in_transport']}; safe episodes {r['safe_episodes']}")
        ok = [f"{k} {'<' if (m['peak'] or 1e9) < TARGET_MB else '>='} {TARGET_MB:.0f} MB"
              for k, m in (("VmRSS", v), ("private", p), ("PSS", pss))]
        grew = {k: m["pct"] for k, m in (("VmRSS", v), ("private", p))}
        print(f"{'':>9}target: {', '.join(ok)}; growth "
              + ", ".join(f"{k} {'<' if abs(x if x is not None else 1e9) < 100 * TARGET_GROWTH else '>='} "
                          f"{100 * TARGET_GROWTH:.0f} %" for k, x in grew.items()))
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
