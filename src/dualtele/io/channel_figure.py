"""`figures/network.png` of a run: per channel, the histogram of the delays its messages
were released with against the configured ones (io/channels.py), and the delivered
delays (send stamp to the tick that used the message).

* A channel model (jitter, loss, a trace): the delays in ms on a plain axis (no offset), and
  the loss, duplicate and reorder counts, the longest gap and the KS statistic in the title.
  The KS statistic is the released delays' against the configured ones moved by the median
  latency on top of them, and the title says by how much (`after +0.61 ms latency`): over a
  real transport every message arrives a little after its configured delay, and the raw
  statistic (1.000 for any constant offset) would only measure that offset.
* A constant delay: the configured delay is a point, against which a KS statistic means
  nothing. The panel shows the delays *after* the configured one (0 = exactly at it), and the
  title says what happened: `constant 400 ms; released +0.61 ms, used +10.0 ms (1 tick) after
  it (p50)`. In the lock-step runner both are 0; three processes use a message at the
  receiver's first tick after its release, one tick after the configured delay when that is a
  whole number of ticks (docs/network.md).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dualtele.io.figures import COLOURS  # noqa: E402

ORDER = ("m1->slave", "slave->m1", "m2->slave", "slave->m2", "m1->m2", "m2->m1")
POINT_S = 1e-6          # a histogram narrower than this is one value: drawn as a line
MIN_SPAN_MS = 2.0       # the narrowest x range shown [ms]


def _step(ax, h: dict, label: str, shift_s: float = 0.0, **kw) -> None:
    if not (h and h.get("counts")):
        return
    e = [(x - shift_s) * 1e3 for x in h["edges_s"]]
    n = sum(h["counts"])
    if h["edges_s"][-1] - h["edges_s"][0] < POINT_S:
        kw.pop("alpha", None)
        ax.vlines([e[0]], 0, 1.0, label=label, colors=kw.get("color"), linestyles=kw.get("linestyle", "solid"),
                  linewidth=kw.get("linewidth", 1.5))
        return
    ax.stairs([c / n for c in h["counts"]], e, label=label, **kw)


def _ms(v: float | None, fmt: str = ".2f") -> str:
    return "n/a" if v is None else f"{v * 1e3:+{fmt}}"


def _constant_title(name: str, c: dict, Ts: float | None) -> str:
    d = c.get("configured_s") or 0.0
    rel = c["network"].get("released", {}).get("p50")
    used = c.get("delivered_error", {}).get("p50")
    if rel is not None and used is not None and abs(rel - d) < POINT_S and abs(used) < POINT_S:
        return f"{name}: constant {d * 1e3:g} ms; every message released and used at it"
    ticks = f" ({used / Ts:.0f} tick{'' if round(used / Ts) == 1 else 's'})" if Ts and used is not None else ""
    return (f"{name}: constant {d * 1e3:g} ms; released {_ms(None if rel is None else rel - d)} ms, "
            f"used {_ms(used, '.1f')} ms{ticks} after it (p50)")


def _model_title(name: str, net: dict) -> str:
    gap = net.get("longest_gap_s")
    lat = net.get("latency_s") or 0.0
    ks = net.get("ks_latency_corrected") if lat else net.get("ks_released_vs_configured")
    d = "n/a" if not ks or ks.get("D") is None else f"{ks['D']:.3f}"
    after = f" after {_ms(lat)} ms latency" if lat else ""
    return (f"{name}: lost {net['lost']}, dup {net['duplicated']}, reord {net['reordered']}, "
            f"gap {'n/a' if gap is None else f'{gap * 1e3:.0f} ms'}, KS D {d}{after}")


def network_figure(channels: dict, title: str, Ts: float | None = None):
    """The figure (the caller closes it), or None when no channel has messages."""
    names = [c for c in ORDER if c in channels and channels[c].get("network")]
    if not any(channels[c].get("accepted") for c in names):
        return None
    fig, axes = plt.subplots(3, 2, figsize=(12, 9))
    for ax, name in zip(axes.flat, names):
        c = channels[name]
        net = c["network"]
        hs = net["histograms"]
        constant = net.get("model", {}).get("kind") == "constant"
        shift = (c.get("configured_s") or 0.0) if constant else 0.0
        _step(ax, hs.get("delivered"), "delivered (send to the tick using it)", shift, color="tab:red", alpha=0.6,
              linewidth=3.5)
        _step(ax, hs.get("released"), "released (send to release)", shift, color=COLOURS.get(name), linewidth=2.0)
        if constant:                        # one value: a line, whatever bins it shares with the others
            ax.axvline(0.0, color="black", linestyle="--", linewidth=1.2, label="configured")
        else:
            _step(ax, hs.get("configured"), "configured", shift, color="black", linestyle="--")
        ax.set_title(_constant_title(name, c, Ts) if constant else _model_title(name, net), fontsize=9)
        ax.set_xlabel(f"delay after the configured {shift * 1e3:g} ms [ms]" if constant else "delay [ms]")
        ax.set_ylabel("fraction of messages")
        lo, hi = ax.get_xlim()
        if hi - lo < MIN_SPAN_MS:
            mid = 0.5 * (lo + hi)
            ax.set_xlim(mid - MIN_SPAN_MS / 2, mid + MIN_SPAN_MS / 2)
        ax.ticklabel_format(axis="x", style="plain", useOffset=False)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def write_network_figure(channels: dict, path: Path, title: str, Ts: float | None = None) -> Path | None:
    """One panel per channel; None (nothing written) when no channel has messages."""
    fig = network_figure(channels, title, Ts)
    if fig is None:
        return None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
