"""What the Rerun viewer shows: the views, their layout, the series' names, colours and default
visibility, and the axis ranges — laid out the way a reader reads the paper's Figs. 3-5.

One column per task axis: positions (x_m1, x_m2, x_s, x_sd), the measured forces (F_h1, F_h2,
F_e; their Kalman estimates listed in the legend but hidden until clicked, since they lie on
top of the measured ones), the desired forces (F_hd1, F_hd2, F_ed, eqs. 7-9) in a view of their
own, and the row the scheme declares (the paper's sliding variable S, a baseline's tracking
error e). Below: the measured channel delays and, for the three-process
runtime only, the loop periods (in lock-step that figure is the host's wall time per simulated
tick, which says nothing about the experiment, so it is neither logged nor shown).

Rules the design follows, each for a fault seen in the real viewer:
- the time panel is set to the experiment time `t`, not the wall clock;
- every time axis runs 20 % past the experiment's end and the legends sit in that margin
  (right-hand corners), so no legend covers a curve;
- the delay view has a fixed range from the configured delays, so that a constant delay
  (lock-step: 0.4 s +- 2e-15) is a flat line, not rounding noise blown up by auto-scaling;
- fitted y ranges (`fitted_ranges`, from a run's time series) contain at least two labelled
  decade ticks: the viewer labels only ticks at powers of ten, so an auto-scaled range such as
  +-0.0085 shows the single label "0";
- colours are those of the PNG figures, made light where the PNG's would vanish on the viewer's
  dark background (x_sd is black there).

The blueprint depends only on the experiment (config) and the runtime, and its ids are derived
from the view names, so every node writes the same blueprint into its .rrd: the files can be
opened in any order, each alone too.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualtele.config import base_dir_of, DIRECTIONS, read_csv_samples
from dualtele.io.panels import third_panel, ylabel
from dualtele.io.timeseries import read_timeseries
from dualtele.topology import AXES, NODES

# the time axes run this fraction past the experiment's end, room for the legends
X_MARGIN, X_MARGIN_NARROW = 0.2, 0.5
DARK_BACKGROUND = "#0d0d0d"         # the plot background of the viewer (dark theme), sampled from screenshots
# where the PNG colour would be invisible on the dark background
DARK_THEME = {"x_sd": "#d0d0d0"}
# entity paths' signals drawn only when the user clicks their legend entry
HIDDEN = ("F_h_hat", "F_e_hat")
_IDS = uuid.UUID("6c0d5f3e-4b1a-4d7e-9b0a-2f9c8e1d7a55")     # namespace of the blueprint's ids


@dataclass(frozen=True)
class View:
    name: str
    contents: tuple[str, ...]        # entity paths or queries
    kind: str                        # "positions", "forces", "desired", "panel", "delays", "period"


def axis_views(ax: str, scheme: str = "paper") -> list[View]:
    """One axis's column: positions, forces, desired forces, and the row the scheme declares
    (its `panel`: the paper's sliding variable S, a baseline's tracking error e)."""
    panel = third_panel(scheme)
    return [
        View(f"positions {ax} [m]", (f"/m1/x/{ax}", f"/m2/x/{ax}", f"/slave/x/{ax}", f"/slave/x_sd/{ax}"),
             "positions"),
        View(f"forces {ax} [N]", (f"/m1/F_h/{ax}", f"/m2/F_h/{ax}", f"/slave/F_e/{ax}", f"/m1/F_h_hat/{ax}",
                                  f"/m2/F_h_hat/{ax}", f"/slave/F_e_hat/{ax}"), "forces"),
        View(f"desired forces {ax} [N]", (f"/m1/r/{ax}", f"/m2/r/{ax}", f"/slave/F_ed/{ax}"), "desired"),
        View(ylabel(panel, ax, scheme), (f"/slave/{panel.signal}/{ax}",), "panel"),
    ]


def views(lockstep: bool, scheme: str = "paper") -> list[View]:
    """Every view of the blueprint, in layout order."""
    out = [v for ax in AXES for v in axis_views(ax, scheme)]
    out.append(View("channel delays [s]", tuple(f"/{n}/delay/**" for n in NODES), "delays"))
    if not lockstep:
        out.append(View("loop period [s]", tuple(f"/{n}/timing/period" for n in NODES), "period"))
    return out


def logs_period(lockstep: bool) -> bool:
    """Whether a node logs its loop period: only real loops have one."""
    return not lockstep


# ------------------------------------------------------------------ series styles
def viewer_colour(key: str | None) -> str | None:
    """The colour of a series in the viewer: the PNG figures' colour, or its dark-theme stand-in."""
    if key is None:
        return None
    if key in DARK_THEME:
        return DARK_THEME[key]
    from dualtele.io.figures import COLOURS
    return COLOURS.get(key)


def rgb(colour: str) -> list[int]:
    from matplotlib.colors import to_rgb
    return [int(round(255 * c)) for c in to_rgb(colour)]


def contrast(a: str, b: str) -> float:
    """WCAG contrast ratio of two colours (1 to 21)."""
    def lum(c):
        v = np.asarray(rgb(c)) / 255.0
        v = np.where(v <= 0.03928, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
        return 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2]
    la, lb = sorted((lum(a), lum(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def hidden_by_default(path: str) -> bool:
    parts = path.strip("/").split("/")
    return len(parts) >= 2 and parts[1] in HIDDEN


def series_lines(path: str, label: str, colour_key: str | None):
    """The static style of one entity: legend name, colour, default visibility."""
    import rerun as rr
    kw: dict = {"names": label}
    col = viewer_colour(colour_key)
    if col is not None:
        kw["colors"] = [rgb(col)]
    if hidden_by_default(path):
        kw["visible_series"] = [False]
    return rr.SeriesLines(**kw)


# ------------------------------------------------------------------ axis ranges
def labelled_range(lo: float, hi: float, pad: float = 0.05, edge: float = 0.06) -> tuple[float, float]:
    """[lo, hi] padded by `pad` of the span and widened, if needed, so that two ticks at a
    multiple of the span's decade (the only ticks the viewer labels) lie at least `edge` of the
    span inside it (a label on the very edge is cut off)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"range of non-finite values ({lo}, {hi})")
    if hi - lo <= 0:
        half = max(abs(hi), 1e-3) / 2
        lo, hi = lo - half, hi + half
    span = hi - lo
    lo, hi = lo - pad * span, hi + pad * span
    for _ in range(8):
        span = hi - lo
        step = 10.0 ** math.floor(math.log10(span))
        k_lo = math.ceil((lo + edge * span) / step - 1e-9)
        k_hi = math.floor((hi - edge * span) / step + 1e-9)
        if k_hi - k_lo + 1 >= 2:
            break
        # too few labelled ticks: take in the next one on the side where that costs less,
        # leaving it `edge` of the new span inside
        t_up, t_down = (k_hi + 1) * step, (k_lo - 1) * step
        hi_new = (t_up - edge * lo) / (1 - edge)
        lo_new = (t_down - edge * hi) / (1 - edge)
        if hi_new - hi <= lo - lo_new:
            hi = hi_new
        else:
            lo = lo_new
    return float(lo), float(hi)


def delay_range(cfg) -> tuple[float, float]:
    """Fixed y range of the delay view: from 0 to above the largest delay the channels are
    configured to have (`delays`, or a `network:` link's base or profile plus its jitter), with
    room for what the transport and the tick add in the three-process runtime."""
    d = max(configured_top(cfg, s, r) for s, r in DIRECTIONS)
    return 0.0, labelled_range(0.0, d + max(0.05, 5 * cfg.timing.Ts), pad=0.0)[1]


def configured_top(cfg, sender: str, receiver: str) -> float:
    """The largest one-way delay [s] a direction's model asks for, but for the tails: the
    highest point of its base or profile, raised to its floor, plus its jitter's scale (a
    uniform's half-width, three of a normal's or a pareto-normal's). Rarer, longer delays and a
    lost message's growing age leave the view at its top."""
    lk, _ = cfg.network.link(sender, receiver)
    top = cfg.base_delay(sender, receiver)
    if lk is None:
        return top
    dm = lk.delay
    p = dm.profile
    if p is not None and p.kind == "sine":
        top = p.offset + abs(p.amplitude)
    elif p is not None and p.kind == "waypoints":
        top = max(v for _, v in p.points)
    elif p is not None:
        top = float(np.max(read_csv_samples(p, base_dir_of(cfg))[1]))
    spread = dm.jitter * (1.0 if dm.distribution == "uniform" else 3.0)
    return max(top, dm.floor) + spread


def fitted_ranges(run_dir: Path, scheme: str = "paper") -> dict[str, tuple[float, float]]:
    """View name -> y range holding the view's curves (hidden ones too), from the run's time
    series files; views whose data are not in the files (delays, periods) are left out."""
    data = {}
    for n in NODES:
        f = Path(run_dir) / f"{n}.csv"
        if f.exists():
            data[n] = read_timeseries(f)
    out = {}
    for v in views(lockstep=False, scheme=scheme):
        vals = []
        for path in v.contents:
            node, sig, *ax = path.strip("/").split("/")
            col = f"{sig}_{ax[0]}" if ax else sig
            if node in data and col in data[node]:
                x = np.asarray(data[node][col], dtype=float)
                x = x[np.isfinite(x)]
                if x.size:
                    vals.append((x.min(), x.max()))
        if vals:
            out[v.name] = labelled_range(min(a for a, _ in vals), max(b for _, b in vals))
    return out


# ------------------------------------------------------------------ the blueprint
def blueprint(cfg, lockstep: bool, ranges: dict[str, tuple[float, float]] | None = None):
    """The viewer layout of a run of `cfg` (lock-step or three processes); `ranges` fixes the
    y ranges of the views it names (see `fitted_ranges`), the others scale to their data."""
    import rerun as rr
    import rerun.blueprint as rrb
    ranges = dict(ranges or {})
    ranges.setdefault("channel delays [s]", delay_range(cfg))
    def x_axis(margin: float):
        end = rr.TimeRangeBoundary.absolute(seconds=cfg.timing.duration * (1 + margin))
        return rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seconds=0.0), end=end))

    def ts_view(v: View, margin: float = X_MARGIN):
        kw = {}
        if v.name in ranges:
            kw["axis_y"] = rrb.ScalarAxis(range=ranges[v.name])
        return rrb.TimeSeriesView(name=v.name, origin="/", contents=list(v.contents), axis_x=x_axis(margin),
                                  plot_legend=rrb.PlotLegend(corner="RightTop", visible=True), **kw)

    vs = views(lockstep, cfg.scheme)
    columns = [rrb.Vertical(*[ts_view(v) for v in axis_views(ax, cfg.scheme)], name=f"axis {ax}") for ax in AXES]
    timing = [ts_view(v, X_MARGIN_NARROW) for v in vs if v.kind in ("delays", "period")]
    root = rrb.Horizontal(*columns, rrb.Vertical(*timing, name="timing"), column_shares=[2, 2, 1])
    _fix_ids(root)
    return rrb.Blueprint(root, rrb.TimePanel(timeline="t", state="collapsed"), collapse_panels=True)


def _fix_ids(node, path: str = "") -> None:
    """Ids from the layout position instead of random ones: the same blueprint in every file."""
    name = getattr(node, "name", None)
    key = f"{path}/{type(node).__name__}:{name}"
    node.id = uuid.uuid5(_IDS, key)
    for i, sub in enumerate(getattr(node, "contents", ()) or ()):
        if hasattr(sub, "id"):
            _fix_ids(sub, f"{key}[{i}]")


