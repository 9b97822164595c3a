"""The per-row divergence check: recorded positions and forces (and their estimates) inside
the run's `limits`, every recorded value finite. One compiled pass over the row in the
common case; the message names the signal only when something is wrong."""

from __future__ import annotations

import math

import numpy as np

from dualtele.jit import kernel
from dualtele.topology import ROLE, layout


@kernel
def row_beyond(row, idx, lim):
    """-1: all row[idx] within lim and the whole row finite; else the first index into idx
    beyond its limit, or -2 for a non-finite value elsewhere."""
    for i in range(idx.shape[0]):
        if not abs(row[idx[i]]) <= lim[i]:
            return i
    for v in row:
        if not math.isfinite(v):
            return -2
    return -1


class DivergenceCheck:
    def __init__(self, cfg, node: str):
        lay = layout(node, cfg.scheme)
        self.node, self.names = node, lay.names
        self.fname = "F_h" if ROLE[node] == "master" else "F_e"
        cols = lambda name: list(range(lay[name].start, lay[name].stop))     # noqa: E731
        self.pos = cols("x")
        self.force = cols(self.fname) + cols(self.fname + "_hat")             # estimates may diverge too
        self.lim_x, self.lim_f = cfg.limits.position, cfg.limits.force
        self.idx = np.array(self.pos + self.force, dtype=np.int64)
        self.lim = np.r_[np.full(len(self.pos), self.lim_x), np.full(len(self.force), self.lim_f)]

    def __call__(self, row: np.ndarray) -> str | None:
        if row_beyond(row, self.idx, self.lim) == -1:
            return None
        mx = float(np.max(np.abs(row[self.pos])))
        mf = float(np.max(np.abs(row[self.force])))
        if mx <= self.lim_x and mf <= self.lim_f:      # False for NaN as well
            bad = [n for n, v in zip(self.names, row) if not np.isfinite(v)]
            return f"{self.node}: non-finite {', '.join(bad[:4])}"
        if not mx <= self.lim_x:
            return f"{self.node}: |x| = {mx:.3g} m beyond limits.position {self.lim_x} m"
        return f"{self.node}: |{self.fname}| or its estimate = {mf:.3g} N beyond limits.force {self.lim_f} N"
