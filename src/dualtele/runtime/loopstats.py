"""Run statistics of a node process, kept beside its loop: every tick's start and end on the
host clock, and at the end the period error, lateness, work and deadline misses, plus each
incoming channel's statistics (bounded, kept by the inbox: io/channels.py)."""

from __future__ import annotations

import numpy as np


def stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "mean": float(a.mean()), "min": float(a.min()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max())}


class LoopStats:
    def __init__(self, n_ticks: int, epoch_ns: int, Ts_ns: int):
        self.starts = np.zeros(n_ticks + 1, dtype=np.int64)
        self.ends = np.zeros(n_ticks + 1, dtype=np.int64)
        self.epoch, self.Ts_ns = epoch_ns, Ts_ns
        self.ran = 0

    def tick(self, k: int, start_ns: int, end_ns: int) -> None:
        self.starts[k] = start_ns
        self.ends[k] = end_ns
        self.ran = k + 1

    def late_ms(self, k: int) -> float:
        return (self.starts[k] - (self.epoch + k * self.Ts_ns)) / 1e6

    @property
    def t_end_s(self) -> float:
        return float((self.starts[self.ran - 1] - self.epoch) / 1e9) if self.ran else 0.0

    def timing(self, Ts: float) -> dict:
        ran, Ts_ns = self.ran, self.Ts_ns
        starts, ends = self.starts[:ran], self.ends[:ran]
        deadlines = self.epoch + np.arange(ran, dtype=np.int64) * Ts_ns
        periods = np.diff(starts)
        misses = int(np.sum(ends[:-1] > deadlines[1:])) + (int(ends[-1] > deadlines[-1] + Ts_ns) if ran else 0)
        return {
            "Ts_s": Ts,
            "period_error_s": stats(np.abs(periods - Ts_ns) / 1e9),
            "period_s": stats(periods / 1e9),
            "lateness_s": stats((starts - deadlines) / 1e9),
            "work_s": stats((ends - starts) / 1e9),
            "deadline_misses": misses,
        }


def channel_stats(inbox) -> dict:
    """The inbox's per-channel statistics: delays, their errors against the configured ones,
    the network part (io/channels.py)."""
    return inbox.delay_stats()
