"""Figures of a sweep (``map.png``).

Every rate is a growth rate in 1/s, as in the CSV (< 0: the loop decays, stable; > 0: it
grows), named by its CSV column: the free response's ``growth_rate``, and with ``--analytic``
the sampled and continuous analyses' ``sa_growth_rate`` and ``an_growth_rate``.

* Two or more varied keys: one panel per combination of the keys after the first two (up to
  12). The background is a growth rate with a colour bar (``sa_growth_rate`` with
  ``--analytic``, the measure meant for the running system; without it, ``growth_rate``), blue
  where the loop decays, red where it grows, on a scale symmetric about zero. A grid of at
  least ``CONTOUR_MIN`` values on both axes is drawn as a filled contour, with the zero contour
  (the stability boundary) a solid line and the continuous analysis' boundary dashed. A
  smaller grid, or an axis of words such as ``scheme`` (nothing lies between two schemes), is
  drawn as cells, each with its value, and no boundary: between a few points a contour would
  only show where the interpolation crosses zero. The free-response verdicts are markers.
* One varied key: the growth rates against the key (sampled and continuous analyses, and the
  free response's with its 95 % interval, markers by verdict) above the slave-position NRMSE
  of the scenario runs.

Axes carry the unit the schema declares for their key.
"""

from __future__ import annotations

import itertools
import math
import textwrap
from pathlib import Path

import numpy as np

from dualtele.analysis.grid import Axis, is_number, point_key
from dualtele.config import field_unit

MARKERS = {"stable": dict(marker="o", facecolor="white", edgecolor="black", label="stable (free response)"),
           "unstable": dict(marker="X", facecolor="black", edgecolor="white", label="unstable (free response)"),
           "undecided": dict(marker="s", facecolor="gold", edgecolor="black", label="undecided (free response)")}


def _num(v) -> float:
    return float(v) if is_number(v) and math.isfinite(v) else math.nan


CONTOUR_MIN = 4     # values on each axis from which a map interpolates a contour and a boundary
CELL_TEXT_MAX = 64  # cells up to which each is labelled with its value

RATES = (("sa_growth_rate", "sampled-loop growth rate"), ("an_growth_rate", "continuous-loop growth rate"),
         ("growth_rate", "free-response growth rate"))


def _field(rows: list[dict]) -> tuple[str, str]:
    """(column, description) of the background: the sampled analysis', else the continuous one's,
    else the free response's growth rate."""
    return next(((c, d) for c, d in RATES[:2] if any(is_number(r.get(c)) for r in rows)), RATES[2])


class _Coord:
    """Positions along one axis: the values themselves, or indices for words."""

    def __init__(self, a: Axis):
        self.a = a
        self.cat = not all(is_number(v) for v in a.values)
        self.pos = {point_key([v]): (i if self.cat else float(v)) for i, v in enumerate(a.values)}
        self.log = (not self.cat and len(a.values) > 2 and min(a.values) > 0
                    and max(a.values) / min(a.values) > 20)
        unit = field_unit(a.key)
        self.label = f"{a.label} [{unit}]" if unit and unit != "-" else a.label

    def of(self, r: dict) -> float:
        return self.pos.get(point_key([r[self.a.label]]), math.nan)

    def grid(self) -> np.ndarray:
        return np.array([self.pos[point_key([v])] for v in self.a.values], float)

    def style(self, ax, which: str) -> None:
        set_scale, set_ticks, set_label = ((ax.set_xscale, ax.set_xticks, ax.set_xlabel) if which == "x"
                                           else (ax.set_yscale, ax.set_yticks, ax.set_ylabel))
        if self.cat:
            set_ticks(range(len(self.a.values)), [str(v) for v in self.a.values])
        elif self.log:
            set_scale("log")
        set_label(self.label)


def _markers(ax, rows, X, Y) -> None:
    for v, st in MARKERS.items():
        sel = [r for r in rows if r.get("verdict") == v]
        if sel:
            ax.scatter([X(r) for r in sel], [Y(r) for r in sel], s=46, zorder=4, linewidths=0.8, clip_on=False, **st)


DPI = 110
CMAP = "RdBu_r"     # blue below zero (decays), red above (grows)


def _title(fig, text: str, width_px: float) -> None:
    chars = max(30, int(width_px / 7.5))
    fig.suptitle(textwrap.fill(text, chars), fontsize=10)


def figure(rows: list[dict], axes: list[Axis], title: str = "sweep"):
    """The map as a matplotlib figure (the caller closes it)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if len(axes) == 1:
        return _plot_1d(plt, rows, axes[0], title)
    return _plot_2d(plt, matplotlib, rows, axes, title)


def plot_map(rows: list[dict], axes: list[Axis], path: Path, title: str = "sweep") -> None:
    import matplotlib.pyplot as plt
    fig = figure(rows, axes, title)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _plot_2d(plt, mpl, rows, axes, title):
    xa, ya, rest = _Coord(axes[0]), _Coord(axes[1]), axes[2:]
    combos = list(itertools.product(*(a.values for a in rest)))[:12] or [()]
    ncol = min(3, len(combos))
    nrow = math.ceil(len(combos) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.8 * ncol + 1.2, 4.0 * nrow + 0.9), squeeze=False,
                            layout="constrained")
    col, desc = _field(rows)

    def get(r):
        return _num(r.get(col))
    vals = np.array([get(r) for r in rows], float)
    vmax = float(np.nanmax(np.abs(vals))) if np.any(np.isfinite(vals)) else 1.0
    vmax = vmax if vmax > 0 else 1.0
    norm = mpl.colors.Normalize(-vmax, vmax)
    levels = np.linspace(-vmax, vmax, 21)
    gx, gy = xa.grid(), ya.grid()
    smooth = not (xa.cat or ya.cat) and len(gx) >= CONTOUR_MIN and len(gy) >= CONTOUR_MIN
    drew_boundary = False
    for k, combo in enumerate(combos):
        ax = axs[k // ncol][k % ncol]
        sel = [r for r in rows if all(point_key([r[a.label]]) == point_key([v]) for a, v in zip(rest, combo))]
        Z = np.full((len(gy), len(gx)), np.nan)
        Zc = np.full_like(Z, np.nan)
        ix = {p: i for i, p in enumerate(gx)}
        iy = {p: i for i, p in enumerate(gy)}
        for r in sel:
            i, j = ix.get(xa.of(r)), iy.get(ya.of(r))
            if i is not None and j is not None:
                Z[j, i] = get(r)
                Zc[j, i] = _num(r.get("an_growth_rate")) if col == "sa_growth_rate" else np.nan
        if smooth and np.isfinite(Z).sum() >= 3:
            ax.contourf(gx, gy, np.ma.masked_invalid(Z), levels=levels, cmap=CMAP, norm=norm, extend="both")
            if np.nanmin(Z) < 0 < np.nanmax(Z):
                ax.contour(gx, gy, np.ma.masked_invalid(Z), levels=[0.0], colors="black", linewidths=1.8)
                drew_boundary = True
            if np.isfinite(Zc).sum() >= 3 and np.nanmin(Zc) < 0 < np.nanmax(Zc):
                ax.contour(gx, gy, np.ma.masked_invalid(Zc), levels=[0.0], colors="dimgrey", linewidths=1.2,
                           linestyles="dashed")
                drew_boundary = True
        else:
            ax.pcolormesh(gx, gy, np.ma.masked_invalid(Z), cmap=CMAP, norm=norm, shading="nearest",
                          edgecolors="white", linewidth=0.5)
            if Z.size <= CELL_TEXT_MAX:
                for (j, i), z in np.ndenumerate(Z):
                    if np.isfinite(z):
                        ax.annotate(f"{z:+.3g}", (gx[i], gy[j]), xytext=(0, -14), textcoords="offset points",
                                    ha="center", va="top", fontsize=7, zorder=5)
        _markers(ax, sel, xa.of, ya.of)
        xa.style(ax, "x")
        ya.style(ax, "y")
        ax.set_title(", ".join(f"{a.label} = {v}" for a, v in zip(rest, combo)) or None, fontsize=9)
    for k in range(len(combos), nrow * ncol):
        axs[k // ncol][k % ncol].axis("off")
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=CMAP)
    fig.colorbar(sm, ax=axs.ravel().tolist(), label=f"{col} [1/s]: {desc}\n< 0 decays, > 0 grows", shrink=0.9)
    present = {r.get("verdict") for r in rows}
    handles = [plt.Line2D([], [], linestyle="none", markersize=7, marker=st["marker"], markerfacecolor=st["facecolor"],
                          markeredgecolor="black", label=st["label"]) for v, st in MARKERS.items() if v in present]
    if smooth:
        handles.append(plt.Line2D([], [], color="black", lw=1.8, label=f"boundary: {col} = 0"))
        if col == "sa_growth_rate" and drew_boundary:
            handles.append(plt.Line2D([], [], color="dimgrey", lw=1.2, ls="--", label="boundary: an_growth_rate = 0"))
    else:
        why = "an axis of words" if xa.cat or ya.cat else f"< {CONTOUR_MIN} values on an axis"
        handles.append(mpl.patches.Patch(facecolor="lightgrey", edgecolor="white",
                                         label=f"a cell per point ({why}), no boundary"))
    fig.legend(handles=handles, loc="outside lower center", ncol=2 if ncol == 1 else min(4, len(handles)),
               fontsize=8, frameon=False)
    _title(fig, f"{title}: stability over {xa.a.label} and {ya.a.label}", fig.get_figwidth() * DPI)
    return fig


def _plot_1d(plt, rows, a: Axis, title):
    xa = _Coord(a)
    rows = sorted((r for r in rows if math.isfinite(xa.of(r))), key=xa.of)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.0, 6.4), sharex=True, layout="constrained",
                                  gridspec_kw={"height_ratios": [3, 2]})
    x = [xa.of(r) for r in rows]
    for c, lab, style in (("sa_growth_rate", "sa_growth_rate: sampled-loop analysis", dict(color="C0", marker=".", lw=1.8)),
                          ("an_growth_rate", "an_growth_rate: continuous-loop analysis", dict(color="C1", ls="--", lw=1.3))):
        if any(is_number(r.get(c)) for r in rows):
            ax.plot(x, [_num(r.get(c)) for r in rows], label=lab, **style)
    fr = [r for r in rows if is_number(r.get("growth_rate"))]
    if fr:
        m = np.array([r["growth_rate"] for r in fr], float)
        lo = np.array([_num(r.get("growth_lo")) for r in fr])
        hi = np.array([_num(r.get("growth_hi")) for r in fr])
        ax.errorbar([xa.of(r) for r in fr], m, yerr=[np.nan_to_num(m - lo), np.nan_to_num(hi - m)], fmt="none",
                    ecolor="grey", capsize=3, lw=1, label="growth_rate: free response, 95% interval")
        _markers(ax, fr, xa.of, lambda r: r["growth_rate"])
    _markers(ax, [r for r in rows if not is_number(r.get("growth_rate"))], xa.of, lambda r: 0.0)
    ax.axhline(0.0, color="black", lw=0.8)
    ylo, yhi = ax.get_ylim()
    ax.axhspan(0.0, max(yhi, 1e-3), color="C3", alpha=0.08, lw=0)
    ax.set_ylim(ylo, yhi)
    ax.set_ylabel("growth rate [1/s] (< 0 decays)")
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, alpha=0.3)
    err = [(xa.of(r), _num(r.get("nrmse_x_s"))) for r in rows]
    err = [(p, e) for p, e in err if math.isfinite(e) and e > 0]
    if err:
        ax2.plot(*zip(*err), "o-", color="C2", ms=4)
        e = [v for _, v in err]
        if max(e) / min(e) > 10:
            ax2.set_yscale("log")
    ax2.set_ylabel("NRMSE of x_s (scenario)")
    ax2.grid(True, alpha=0.3)
    xa.style(ax2, "x")
    _title(fig, f"{title}: growth rate and tracking over {a.label}", fig.get_figwidth() * DPI)
    return fig
