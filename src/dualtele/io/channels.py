"""The per-channel part of stats.json, channels.json, metrics.json and the run summary, from a
channel's bounded statistics (network/hist.py, io/channel_stats.py).

A channel's record keeps the figures reported before channel models existed (received,
accepted, drops; mean/p50/p99/max of the send-to-release delay; `configured_s`; `error`,
`delivered`, `delivered_error`) and adds `network`: the configured model, the counts of what
the model lost and duplicated and the receiver dropped as reordered or duplicate, the
longest gap between accepted messages (time and sequence numbers), the delivered-delay
percentiles and histogram, and the two-sample KS statistic of the released delays against
the configured ones (each released message's delay on a zero-latency transport).

On disk the full records go to `channels.json`; `metrics.json` keeps one flat record per
channel (:func:`compact`): the counts, the delays' p50/p99/max and, for a channel model that
is not a constant delay, what the model did (loss, duplicates, reordering, the KS statistics).
"""

from __future__ import annotations

import numpy as np

from dualtele.network.hist import EDGES, GR, HR, HS
from dualtele.io.channel_stats import display_histogram, ks_two_sample, summary

PERCENTILES = (1, 10, 50, 90, 99, 99.9)


def percentiles(row: np.ndarray, n: int) -> dict:
    if n == 0:
        return {}
    cum = np.cumsum(row)
    out = {}
    for q in PERCENTILES:
        i = min(int(np.searchsorted(cum, q / 100 * n)), len(row) - 1)
        out[f"p{q:g}".replace(".", "")] = 0.5 * (float(EDGES[i]) + float(EDGES[i + 1] - 1)) * 1e-9
    return out


def channel_record(ch) -> dict:
    """The record of one incoming channel (a transport.inbox.PeerChannel)."""
    H, A, G = ch.H, ch.A, ch.G
    model = ch.line.model
    rec = {"received": ch.received, "accepted": ch.accepted, "drops": dict(ch.drops)}
    d = summary(H[HR.delay], A[HR.delay])
    if d["n"]:
        rec.update(mean=d["mean"], p50=d["p50"], p99=d["p99"], max=d["max"])
        rec["error"] = summary(H[HR.delay_err], A[HR.delay_err])
    rec["configured_s"] = model.base_ns * 1e-9
    rec["delivered"] = summary(H[HR.delivered], A[HR.delivered])
    rec["delivered_error"] = summary(H[HR.delivered_err], A[HR.delivered_err])
    n_del = int(A[HR.delivered, HS.n])
    shown = (("delivered", HR.delivered), ("released", HR.released), ("configured", HR.configured))
    used = [h for _, h in shown if A[h, HS.n]]
    span = (int(min(A[h, HS.min] for h in used)), int(max(A[h, HS.max] for h in used))) if used else None
    hists = {k: display_histogram(H[h], A[h], span=span) for k, h in shown}
    rec["network"] = {
        "model": model.summary,
        "lost": ch.line.lost,
        "duplicated": ch.line.duplicated,
        "reordered": int(ch.drops.get("reordered", 0)),
        "duplicates_dropped": int(ch.drops.get("duplicate", 0)),
        "longest_gap_s": int(G[GR.max_gap]) * 1e-9 if ch.accepted > 1 else None,
        "longest_seq_gap": int(G[GR.max_seq_gap]),
        "delivered_percentiles_s": percentiles(H[HR.delivered], n_del),
        "released": summary(H[HR.released], A[HR.released]),
        "configured": summary(H[HR.configured], A[HR.configured]),
        "ks_released_vs_configured": ks_two_sample(H[HR.released], H[HR.configured]),
        # the same with the configured delays moved by the median of the measured latency on
        # top of them (transport + the sender's tick work): the distributions' shapes compared
        "latency_s": _latency_ns(rec, H, A) * 1e-9,
        "ks_latency_corrected": ks_two_sample(H[HR.released], H[HR.configured], _latency_ns(rec, H, A)),
        "histograms": hists,
        "resolution": "counts, mean, min, max exact; percentiles within 0.1 % (bins of 1024 per octave)",
    }
    return rec


def _latency_ns(rec: dict, H, A) -> float:
    """The median latency on top of the configured delay: the per-message error's median, or
    (netem mode, no per-message error) the difference of the two medians."""
    e = rec.get("error", {})
    if e.get("n"):
        return e["p50"] * 1e9
    r, c = summary(H[HR.released], A[HR.released]), summary(H[HR.configured], A[HR.configured])
    return (r["p50"] - c["p50"]) * 1e9 if r["n"] and c["n"] else 0.0


CHANNELS_FILE = "channels.json"


def compact(rec: dict) -> dict:
    """metrics.json's flat record of one channel (the full record is in channels.json)."""
    net = rec.get("network", {})
    model = net.get("model", {})
    out = {"model": model.get("kind", "constant"), "configured_s": rec.get("configured_s"),
           "received": rec.get("received"), "accepted": rec.get("accepted"), "drops": rec.get("drops", {})}
    for name, st in (("delay", rec), ("delivered", rec.get("delivered", {}))):
        for q in ("p50", "p99", "max"):
            out[f"{name}_{q}_s"] = st.get(q)
    if model.get("kind") == "model":
        ks, kc = net.get("ks_released_vs_configured", {}), net.get("ks_latency_corrected", {})
        out.update(lost=net.get("lost"), duplicated=net.get("duplicated"), reordered=net.get("reordered"),
                   longest_gap_s=net.get("longest_gap_s"), latency_s=net.get("latency_s"),
                   ks_D=ks.get("D"), ks_p=ks.get("p"), ks_latency_corrected_D=kc.get("D"))
    return out


def for_disk(metrics: dict) -> tuple[dict, dict]:
    """(metrics.json's content, channels.json's): the metrics with flat channel records, and the full ones."""
    full = metrics.get("channels", {})
    return {**metrics, "channels": {k: compact(v) for k, v in full.items()}}, full


def channel_lines(channels: dict) -> list[str]:
    """The run summary's lines per channel."""
    lines = []
    for name, c in sorted(channels.items()):
        if "mean" not in c:
            lines.append(f"  {name:9s} no messages")
            continue
        net = c.get("network", {})
        lines.append(f"  {name:9s} delay mean {c['mean'] * 1e3:.2f} ms, p50 {c['p50'] * 1e3:.2f}, "
                     f"p99 {c['p99'] * 1e3:.2f}, max {c['max'] * 1e3:.2f} (configured "
                     f"{_configured(c, net)}), accepted {c['accepted']}/{c['received']}"
                     + (f", drops {c['drops']}" if c.get("drops") else ""))
        if net.get("model", {}).get("kind") == "model":
            ks = net.get("ks_released_vs_configured", {})
            gap = net.get("longest_gap_s")
            lines.append(f"  {'':9s} lost {net['lost']}, duplicated {net['duplicated']}, reordered "
                         f"{net['reordered']}, longest gap {'n/a' if gap is None else f'{gap * 1e3:.0f} ms'}"
                         f" ({net['longest_seq_gap']} seq); released vs configured KS D = "
                         f"{'n/a' if ks.get('D') is None else format(ks['D'], '.3f')}"
                         f" (p = {'n/a' if ks.get('p') is None else format(ks['p'], '.2g')})"
                         + _corrected(net, c))
    return lines


def _corrected(net: dict, c: dict) -> str:
    k = net.get("ks_latency_corrected", {})
    lat = net.get("latency_s")
    if k.get("D") is None or not lat:
        return ""
    return f", {k['D']:.3f} with the configured moved by the median latency {lat * 1e3:.2f} ms (p = {k['p']:.2g})"


def _configured(c: dict, net: dict) -> str:
    m = net.get("model", {})
    if m.get("kind") != "model":
        return f"{c.get('configured_s', float('nan')) * 1e3:.0f} ms"
    d = m["delay"]
    what = "profile" if d.get("profile") else f"{d['base'] * 1e3:.0f} ms"
    if d.get("jitter"):
        what += f" + {d['distribution']} jitter {d['jitter'] * 1e3:.1f} ms"
    return what + f", {m.get('ordering')}"
