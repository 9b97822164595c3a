"""`figures/network.png` of a run: per channel, the histogram of the delays its messages
were released with against the configured ones (io/channels.py), and the delivered
delays (send stamp to the tick that used the message), with the loss, duplicate and reorder
counts, the longest gap and the KS statistic in the panel's title."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dualtele.io.figures import COLOURS  # noqa: E402

ORDER = ("m1->slave", "slave->m1", "m2->slave", "slave->m2", "m1->m2", "m2->m1")


def _step(ax, h: dict, label: str, **kw) -> None:
    if h and h.get("counts"):
        e = [x * 1e3 for x in h["edges_s"]]
        n = sum(h["counts"])
        ax.stairs([c / n for c in h["counts"]], e, label=label, **kw)


def write_network_figure(channels: dict, path: Path, title: str) -> Path | None:
    """One panel per channel; None (nothing written) when no channel has messages."""
    names = [c for c in ORDER if c in channels and channels[c].get("network")]
    if not any(channels[c].get("accepted") for c in names):
        return None
    fig, axes = plt.subplots(3, 2, figsize=(12, 9))
    for ax, name in zip(axes.flat, names):
        c = channels[name]
        net = c["network"]
        hs = net["histograms"]
        _step(ax, hs.get("configured"), "configured", color="black", linestyle="--")
        _step(ax, hs.get("released"), "released (send to release)", color=COLOURS.get(name), linewidth=1.5)
        _step(ax, hs.get("delivered"), "delivered (send to the tick using it)", color="tab:red", alpha=0.6)
        ks = net.get("ks_released_vs_configured", {})
        gap = net.get("longest_gap_s")
        d = "n/a" if ks.get("D") is None else f"{ks['D']:.3f}"
        ax.set_title(f"{name}: lost {net['lost']}, dup {net['duplicated']}, reord {net['reordered']}, "
                     f"gap {'n/a' if gap is None else f'{gap * 1e3:.0f} ms'}, KS D {d}", fontsize=9)
        ax.set_xlabel("delay [ms]")
        ax.set_ylabel("fraction of messages")
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
