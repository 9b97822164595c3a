"""Run statistics of a node process, kept beside its loop: each incoming channel's
send-to-release and delivered delays against the configured delay (the loop's timing is in
runtime/tickstats.py)."""

from __future__ import annotations

import numpy as np

from dualtele.transport.delay import channel_delay


def stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "mean": float(a.mean()), "min": float(a.min()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def channel_stats(inbox, delays) -> dict:
    """The inbox's per-channel statistics with the configured delay and the errors against it."""
    chans = inbox.delay_stats()
    for p, ch in inbox.channels.items():
        key = f"{p}->{inbox.node}"
        d_cfg = channel_delay(delays, p, inbox.node)
        chans[key]["configured_s"] = d_cfg
        dl = np.asarray(ch.delivered_ns, dtype=float) / 1e9
        chans[key]["delivered"] = stats(dl)
        chans[key]["delivered_error"] = stats(dl - d_cfg) if dl.size else {"n": 0}
        if "mean" in chans[key]:
            chans[key]["error"] = stats(np.asarray(ch.delays_ns, dtype=float) / 1e9 - d_cfg)
    return chans
