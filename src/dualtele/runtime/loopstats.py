"""Run statistics of a node process, kept beside its loop: each incoming channel's statistics
(bounded, kept by the inbox: io/channels.py); the loop's timing is in runtime/tickstats.py."""

from __future__ import annotations

import numpy as np


def stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "mean": float(a.mean()), "min": float(a.min()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def channel_stats(inbox) -> dict:
    """The inbox's per-channel statistics: delays, their errors against the configured ones,
    the network part (io/channels.py)."""
    return inbox.delay_stats()
