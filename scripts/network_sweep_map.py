#!/usr/bin/env python
"""The jitter x loss map of docs/network.md from `dualtele sweep` folders: per sweep, the
slave's tracking error (NRMSE of x_s) as a heat map with each point's free-response verdict.

    for ord in fifo udp-like; do for gap in 0.2 2; do
      dualtele sweep configs/paper/exp1.yaml --set network.all.ordering=$ord --set safety.stale_gap=$gap \\
        --vary network.all.delay.jitter=0,0.01,0.02,0.05,0.1,0.2,0.4 \\
        --vary network.all.loss.p=0,0.1,0.3,0.5,0.7,0.8,0.9,0.95 --out sweeps/$ord-gap$gap
    done; done
    python scripts/network_sweep_map.py sweeps/fifo-gap0.2 sweeps/fifo-gap2 sweeps/udp-like-gap0.2 \\
        sweeps/udp-like-gap2 --out docs/img/network-sweep-exp1.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

JIT, LOSS = "network.all.delay.jitter", "network.all.loss.p"
MARK = {"stable": "", "unstable": "X", "undecided": "?"}


def grid(folder: Path):
    rows = list(csv.DictReader((folder / "sweep.csv").open()))
    J = sorted({float(r[JIT]) for r in rows})
    L = sorted({float(r[LOSS]) for r in rows})
    E = np.full((len(J), len(L)), np.nan)
    V = np.full((len(J), len(L)), "", dtype=object)
    for r in rows:
        i, k = J.index(float(r[JIT])), L.index(float(r[LOSS]))
        E[i, k] = float(r["nrmse_x_s"]) if r["nrmse_x_s"] else np.nan
        V[i, k] = MARK.get(r["verdict"], "?") + ("" if r["within_limits"] == "True" else "!")
    return J, L, E, V


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    n = len(a.folders)
    cols = 2 if n > 1 else 1
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(6.2 * cols, 4.6 * ((n + cols - 1) // cols)),
                             squeeze=False)
    for ax, folder in zip(axes.flat, a.folders):
        J, L, E, V = grid(folder)
        im = ax.imshow(E, origin="lower", cmap="viridis_r", vmin=0.1, vmax=0.8, aspect="auto")
        for i in range(len(J)):
            for k in range(len(L)):
                ax.text(k, i, f"{E[i, k]:.2f}{V[i, k]}", ha="center", va="center", fontsize=7,
                        color="white" if E[i, k] > 0.45 else "black")
        ax.set_xticks(range(len(L)), [f"{x:g}" for x in L])
        ax.set_yticks(range(len(J)), [f"{x * 1e3:g}" for x in J])
        ax.set_xlabel("loss probability p (every channel and direction)")
        ax.set_ylabel("jitter std [ms] (normal)")
        ax.set_title(folder.name, fontsize=10)
        fig.colorbar(im, ax=ax, label="NRMSE of x_s")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle("experiment 1 (400 ms, 100 Hz): tracking error; X unstable free response, ? undecided")
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=80)
    print(a.out)


if __name__ == "__main__":
    main()
