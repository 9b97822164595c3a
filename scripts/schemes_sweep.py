#!/usr/bin/env python
"""The delay sweep of docs/schemes.md: every scheme on the paper's three experiments with all
three channel delays set to d = 0.05 ... 1.0 s, through `dualtele sweep` (scheme x d, the
free-response verdict and the scenario objectives per point), and one figure per
experiment: the free response's decay rate, the NRMSE of x_s and of F_e against d, a line
per scheme.

    python scripts/schemes_sweep.py [--out DIR] [--img DIR] [--workers N] [--experiments exp1,exp2_soft,exp3_hard]

The sweep folders (resumable) go to --out (default runs/schemes-sweep), the figures to --img
(default docs/img); a summary per scheme and experiment is printed.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DELAYS = "0.05:1.0:0.05"
SCHEMES = "paper,direct,wave,tdpa"


def sweep(name: str, out: Path, workers: int | None) -> Path:
    from dualtele.analysis.backends import make_backend
    from dualtele.analysis.grid import parse_vary
    from dualtele.analysis.sweep import Sweep
    from dualtele.config import base_dir_of, load_config, to_plain
    path = ROOT / "configs" / "paper" / f"{name}.yaml"
    cfg = load_config(path)
    axes = [parse_vary(f"scheme={SCHEMES}"), parse_vary(f"d={DELAYS}")]
    sw = Sweep(to_plain(cfg), axes, out / name, str(path), base_dir_of(cfg), False)
    sw.run(progress=sys.stderr.isatty(), backend=make_backend(None, workers))
    return out / name / "sweep.csv"


def _f(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def figure(name: str, csv_path: Path, img: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from dualtele.io.compare_figures import scheme_colours
    rows = list(csv.DictReader(open(csv_path)))
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 8.5), sharex=True, layout="constrained")
    for sc in SCHEMES.split(","):
        rs = sorted((r for r in rows if r["scheme"] == sc), key=lambda r: _f(r["d"]))
        d = [_f(r["d"]) for r in rs]
        col = scheme_colours(SCHEMES.split(","))[sc]
        axs[0].plot(d, [-_f(r["growth_rate"]) for r in rs], "-", color=col, lw=1.2, label=sc)
        for r in rs:
            v = r["verdict"]
            y = -_f(r["growth_rate"])
            y = y if math.isfinite(y) else -1.0      # diverged before a rate could be fitted: shown at -1
            axs[0].plot(_f(r["d"]), y, "X" if v == "unstable" else ("s" if v == "undecided" else "o"), color=col,
                        ms=5, mfc=col if v != "stable" else "white")
        axs[1].plot(d, [_f(r["nrmse_x_s"]) for r in rs], "o-", color=col, ms=3, lw=1.2, label=sc)
        axs[2].plot(d, [_f(r["nrmse_F_e"]) for r in rs], "o-", color=col, ms=3, lw=1.2, label=sc)
    axs[0].axhline(0.0, color="black", lw=0.8)
    axs[0].set_ylabel("free-response decay rate [1/s]")
    axs[1].set_ylabel("NRMSE x_s (scenario)")
    axs[2].set_ylabel("NRMSE F_e (scenario)")
    axs[2].set_xlabel("d = d1 = d2 = d3 [s]")
    for a in axs:
        a.grid(alpha=0.3)
    axs[0].legend(fontsize=8, ncol=4, loc="best")
    axs[0].set_title("> 0 decays; o stable, X unstable, squares undecided (free response)", fontsize=9)
    fig.suptitle(f"{name}: the schemes over the channel delay (100 Hz)")
    p = img / f"schemes_sweep_{name}.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    from PIL import Image                            # matplotlib's own dependency: a 64-colour PNG, 1/4 the size
    Image.open(p).convert("RGB").quantize(64).save(p, optimize=True)
    return p


def summary(name: str, csv_path: Path) -> None:
    rows = list(csv.DictReader(open(csv_path)))
    for sc in SCHEMES.split(","):
        rs = sorted((r for r in rows if r["scheme"] == sc), key=lambda r: _f(r["d"]))
        bad = [r["d"] for r in rs if r["verdict"] == "unstable"]
        und = [r["d"] for r in rs if r["verdict"] == "undecided"]
        out_lim = [r["d"] for r in rs if r["within_limits"] != "True"]
        xs = [_f(r["nrmse_x_s"]) for r in rs]
        fe = [_f(r["nrmse_F_e"]) for r in rs]
        print(f"  {name:10s} {sc:7s} unstable at d = {','.join(bad) or '-'}; undecided {','.join(und) or '-'}; "
              f"scenario out of limits {','.join(out_lim) or '-'}; NRMSE x_s {min(xs):.3f}-{max(xs):.3f}, "
              f"F_e {min(fe):.3f}-{max(fe):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "schemes-sweep")
    ap.add_argument("--img", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--experiments", default="exp1,exp2_soft,exp3_hard")
    a = ap.parse_args()
    a.img.mkdir(parents=True, exist_ok=True)
    for name in a.experiments.split(","):
        p = sweep(name, a.out, a.workers)
        print(f"{name}: {p}, {figure(name, p, a.img)}")
        summary(name, p)


if __name__ == "__main__":
    main()
