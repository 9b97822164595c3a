"""Reading the bounded channel statistics (network/hist.py): the figures of stats.json and
metrics.json (count, mean, min, p50, p99, max [s]), a display histogram, and the two-sample
Kolmogorov-Smirnov statistic of the released against the configured delays.

Exact: counts, mean, min, max. Percentiles: the bin holding the rank, read at its middle and
kept within [min, max]: within 0.1 % of the value (1 ns below 2 µs). The KS statistic is the
largest difference of the two empirical CDFs with each bin's count at its middle; values
closer than a bin's width (< 0.1 % of them) count as equal; its p-value is the asymptotic
Kolmogorov distribution's (scipy.stats.kstwobign) at sqrt(n m / (n + m)) D.
"""

from __future__ import annotations

import numpy as np

from dualtele.network.hist import EDGES, HS

DISPLAY_BINS = 40


def summary(row: np.ndarray, acc: np.ndarray, scale: float = 1e-9) -> dict:
    """{n, mean, min, p50, p99, max} [s] of one histogram row and its accumulators."""
    n = int(acc[HS.n])
    if n == 0:
        return {"n": 0}
    lo, hi = int(acc[HS.min]), int(acc[HS.max])
    out = {"n": n, "mean": float(acc[HS.sum]) / n * scale, "min": lo * scale}
    cum = np.cumsum(row)
    for name, q in (("p50", 0.5), ("p99", 0.99)):
        i = int(np.searchsorted(cum, q * n, side="left"))
        i = min(i, len(row) - 1)
        mid = 0.5 * (float(EDGES[i]) + float(EDGES[i + 1] - 1))
        out[name] = min(max(mid, lo), hi) * scale
    out["max"] = hi * scale
    return out


def display_histogram(row: np.ndarray, acc: np.ndarray, bins: int = DISPLAY_BINS,
                      span: tuple[int, int] | None = None) -> dict:
    """`bins` equal-width bins over `span` (default [min, max]) [ns], edges given in s: the
    fine bins summed by their middles."""
    n = int(acc[HS.n])
    if n == 0:
        return {"edges_s": [], "counts": []}
    lo, hi = span if span is not None else (int(acc[HS.min]), int(acc[HS.max]))
    nz = np.nonzero(row)[0]
    mids = 0.5 * (EDGES[nz].astype(float) + EDGES[nz + 1].astype(float))
    mids = np.clip(mids, lo, hi)
    if hi == lo:
        return {"edges_s": [lo * 1e-9, (hi + 1) * 1e-9], "counts": [n]}
    edges = np.linspace(lo, hi, bins + 1)
    counts, _ = np.histogram(mids, edges, weights=row[nz])
    return {"edges_s": [float(e) * 1e-9 for e in edges], "counts": [int(c) for c in counts]}


def ks_two_sample(a: np.ndarray, b: np.ndarray, shift_ns: float = 0.0) -> dict:
    """Two histogram rows on the same bins, `b` shifted by `shift_ns`: the KS statistic D (the
    largest difference of the empirical CDFs, each bin's count at its middle), the asymptotic
    p-value, the sizes."""
    na, nb = int(a.sum()), int(b.sum())
    if na == 0 or nb == 0:
        return {"D": None, "p": None, "n": na, "m": nb}
    ia, ib = np.nonzero(a)[0], np.nonzero(b)[0]
    mid = 0.5 * (EDGES[:-1].astype(float) + EDGES[1:].astype(float))
    x = np.concatenate([mid[ia], mid[ib] + shift_ns])
    w = np.concatenate([a[ia] / na, -b[ib] / nb])
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order]
    last = np.r_[x[1:] != x[:-1], True]           # the CDFs' difference after each distinct point
    D = float(np.max(np.abs(np.cumsum(w)[last])))
    # the Kolmogorov distribution's survival function (scipy.stats.kstwobign.sf, the same
    # values): scipy.special loads in ~30 ms, scipy.stats in ~0.5 s, which a node would pay at
    # its stop, inside the 1 s it has to stop in (docs/faults.md)
    from scipy.special import kolmogorov
    en = np.sqrt(na * nb / (na + nb))
    return {"D": D, "p": float(kolmogorov(en * D)), "n": na, "m": nb}
