#!/usr/bin/env python
"""Soak test (not in CI): the three nodes at 1 kHz over Zenoh for a long run, reporting per
process the memory growth, deadline misses, dropped/lost messages and safety episodes.

    python scripts/soak.py                 # 10 minutes
    python scripts/soak.py --minutes 3 --out /tmp/soak

Memory is the resident set size (VmRSS) of each node process, sampled every few seconds;
growth is measured from the end of the first tenth of the run (imports, preallocated
buffers and Zenoh's pools are in place by then) to the end.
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


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "smoke.yaml")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default: a fresh temporary one)")
    ap.add_argument("--sample", type=float, default=5.0, help="memory sampling period [s]")
    ap.add_argument("--base-port", type=int, default=27461)
    a = ap.parse_args()

    from dualtele.runtime.launcher import CLI_OF, Launcher, describe_exit
    out = a.out or Path(tempfile.mkdtemp(prefix="dualtele-soak-"))
    dur = a.minutes * 60
    overrides = ["timing.Ts=0.001", f"timing.duration={dur}", "output.figures=false",
                 f"transport.session_id=soak-{uuid.uuid4().hex[:8]}", f"transport.base_port={a.base_port}",
                 "transport.start_timeout=60"]
    samples: dict[str, list[tuple[float, float]]] = {}
    print(f"soak: {a.minutes:g} min at 1 kHz into {out}", flush=True)
    t0 = time.monotonic()
    with Launcher(a.config, out, overrides, echo=lambda s: print(s, flush=True)) as la:
        la.start_all()
        pids = {n: p.pid for n, p in la.procs.items()}
        while la.running() and time.monotonic() - t0 < dur + 120:
            now = time.monotonic() - t0
            for n, pid in pids.items():
                m = rss_mb(pid)
                if m is not None:
                    samples.setdefault(n, []).append((now, m))
            time.sleep(a.sample)
        codes = la.wait(timeout=30)
    report = {"minutes": a.minutes, "out": str(out), "nodes": {}}
    for n in ("m1", "m2", "slave"):
        st = json.loads((out / f"{n}.stats.json").read_text())
        s = samples.get(n, [])
        ts = [t for t, _ in s]
        t_start = ts[0] + 0.1 * (ts[-1] - ts[0]) if ts else 0
        after = [(t, m) for t, m in s if t >= t_start]
        growth = after[-1][1] - after[0][1] if len(after) > 1 else None
        span = (after[-1][0] - after[0][0]) / 60 if len(after) > 1 else None
        chans = st["channels"]
        report["nodes"][n] = {
            "exit": describe_exit(codes.get(n)),
            "ticks": st["ticks"], "ticks_planned": st["ticks_planned"],
            "rss_mb_first": s[0][1] if s else None, "rss_mb_peak": max((m for _, m in s), default=None),
            "rss_growth_mb": growth, "rss_growth_mb_per_min": growth / span if growth is not None and span else None,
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
    for n, r in report["nodes"].items():
        print(f"{CLI_OF[n]:>7}: {r['exit']}; RSS {r['rss_mb_first']:.0f} -> peak {r['rss_mb_peak']:.0f} MB, "
              f"growth {r['rss_growth_mb']:+.1f} MB ({r['rss_growth_mb_per_min']:+.2f} MB/min); "
              f"misses {r['deadline_misses']} of {r['ticks']}; invalid dropped {r['dropped_invalid']}; "
              f"lost in transport {r['lost_in_transport']}; safe episodes {r['safe_episodes']}")
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
