"""A node process's loop timing in bounded memory: every tick's number, start and end on the
host clock go into a fixed block; the statistics at the end are the period, its error against
Ts, the lateness against the deadline, the work per tick, the deadline misses, and the stalls
after which the loop resynchronised to the clock (runtime/pacing.py `resync`: the ticks it
skipped, and the first few stalls with their time).

While a run fits in one block (RAW_TICKS ticks: 65 s at 1 kHz, 11 min at 100 Hz) every
statistic is exact (the percentiles are numpy's, over every tick). A longer run folds each
full block into summaries: count, mean, min and max stay exact, the percentiles come from a
histogram of fixed log-spaced bins (exact counts; a value is known to within one bin, 0.5 %),
so a day-long run needs the same memory as a minute-long one. The block is written in full at
start-up, so the resident memory does not creep up while it fills.
"""

from __future__ import annotations

import math

import numpy as np

from dualtele.runtime.loopstats import stats as exact_stats

RAW_TICKS = 1 << 16
MAX_STALLS = 20                               # stalls listed one by one (all are counted)
FOLD_TICKS = 1 << 12                          # ticks summarised per pass of a fold
LO_S, HI_S, RATIO = 1e-8, 1e3, 1.005          # histogram range [s] and bin ratio
N_BINS = int(math.ceil(math.log(HI_S / LO_S) / math.log(RATIO))) + 2     # + below LO, above HI
_LOG_LO, _LOG_R = math.log(LO_S), math.log(RATIO)


class Summary:
    """Count, sum, min, max and a fixed log-bin histogram of non-negative values [s]."""

    def __init__(self) -> None:
        self.n, self.sum, self.min, self.max = 0, 0.0, math.inf, -math.inf
        self.counts = np.zeros(N_BINS, dtype=np.int64)

    def add(self, v: np.ndarray) -> None:
        if v.size == 0:
            return
        self.n += int(v.size)
        self.sum += float(v.sum())
        self.min, self.max = min(self.min, float(v.min())), max(self.max, float(v.max()))
        with np.errstate(divide="ignore", invalid="ignore"):
            idx = np.floor((np.log(np.maximum(v, 0.0)) - _LOG_LO) / _LOG_R) + 1
        idx = np.clip(np.nan_to_num(idx, nan=0.0, neginf=0.0), 0, N_BINS - 1).astype(np.int64)
        self.counts += np.bincount(idx, minlength=N_BINS)

    def _value(self, i: int) -> float:
        """The order statistic i (0-based), to within its bin (the bin's geometric centre)."""
        b = int(np.searchsorted(np.cumsum(self.counts), i, side="right"))
        v = LO_S * RATIO ** (b - 0.5) if 0 < b < N_BINS - 1 else (self.min if b == 0 else self.max)
        return min(max(v, self.min), self.max)

    def percentile(self, q: float) -> float:
        rank = q / 100.0 * (self.n - 1)             # numpy's default (linear) rule
        lo, hi = math.floor(rank), math.ceil(rank)
        a = self._value(lo)
        return a + (rank - lo) * (self._value(hi) - a) if hi != lo else a

    def stats(self) -> dict:
        if self.n == 0:
            return {"n": 0}
        return {"n": self.n, "mean": self.sum / self.n, "min": self.min, "p50": self.percentile(50),
                "p99": self.percentile(99), "max": self.max, "resolution": RATIO - 1.0}


class LoopStats:
    def __init__(self, n_ticks: int, epoch_ns: int, Ts_ns: int):
        size = min(n_ticks + 1, RAW_TICKS)
        self.starts = np.full(size, -1, dtype=np.int64)     # written now: no creeping RSS
        self.ends = np.full(size, -1, dtype=np.int64)
        self.ks = np.full(size, -1, dtype=np.int64)         # the tick numbers (a stall skips some)
        self.epoch, self.Ts_ns = epoch_ns, Ts_ns
        self.ran = 0
        self.last_start = 0
        self.folded = 0                    # ticks already in the summaries
        self.misses = 0
        self.skipped = 0                   # ticks skipped after stalls, never run
        self.n_stalls = 0
        self.stalls: list[dict] = []       # the first MAX_STALLS: {t_s, late_s, skipped}
        self.sums = {k: Summary() for k in ("period_error_s", "period_s", "lateness_s", "work_s")}
        self._prev_start: int | None = None

    def tick(self, k: int, start_ns: int, end_ns: int) -> None:
        """Tick k (increasing; after a stall some numbers are skipped) started and ended at
        these host times."""
        i = self.ran - self.folded
        if i == len(self.starts):
            self._fold(i)
            i = 0
        self.starts[i] = start_ns
        self.ends[i] = end_ns
        self.ks[i] = k
        self.last_start = start_ns
        self.ran += 1

    def stall(self, k: int, k_now: int, now_ns: int) -> None:
        """The loop, due to run tick k, found itself at `now_ns` and resynchronised to tick
        k_now: the ticks k .. k_now - 1 are skipped."""
        self.skipped += k_now - k
        self.n_stalls += 1
        if len(self.stalls) < MAX_STALLS:
            self.stalls.append({"t_s": k * self.Ts_ns / 1e9,
                                "late_s": (now_ns - self.epoch - k * self.Ts_ns) / 1e9, "skipped": k_now - k})

    def stall_stats(self) -> dict:
        return {"count": self.n_stalls, "ticks_skipped": self.skipped, "first": list(self.stalls)}

    def _fold(self, m: int) -> None:
        """Summarise the block's first m ticks (ticks folded .. folded + m - 1), FOLD_TICKS at a
        time: the temporaries stay small (a few 32 KB arrays, reused by the allocator), where
        one pass over a full block took ~4 MB of heap that the process kept."""
        for a in range(0, m, FOLD_TICKS):
            b = min(m, a + FOLD_TICKS)
            self._fold_part(self.starts[a:b], self.ends[a:b], self.ks[a:b])

    def _fold_part(self, starts: np.ndarray, ends: np.ndarray, ks: np.ndarray) -> None:
        m = len(starts)
        deadlines = self.epoch + ks * self.Ts_ns
        prev = starts[:-1] if self._prev_start is None else np.concatenate([[self._prev_start], starts[:-1]])
        periods = starts[len(starts) - len(prev):] - prev
        s = self.sums
        s["period_s"].add(periods / 1e9)
        s["period_error_s"].add(np.abs(periods - self.Ts_ns) / 1e9)
        s["lateness_s"].add((starts - deadlines) / 1e9)
        s["work_s"].add((ends - starts) / 1e9)
        self.misses += int(np.sum(ends > deadlines + self.Ts_ns))    # ended after the next tick's deadline
        self._prev_start = int(starts[-1]) if m else self._prev_start
        self.folded += m

    def late_ms(self, k: int) -> float:
        return (self.last_start - (self.epoch + k * self.Ts_ns)) / 1e6

    @property
    def t_end_s(self) -> float:
        return float((self.last_start - self.epoch) / 1e9) if self.ran else 0.0

    def timing(self, Ts: float) -> dict:
        ran, Ts_ns = self.ran, self.Ts_ns
        if self.folded == 0:                 # the whole run is in the block: exact
            starts, ends = self.starts[:ran], self.ends[:ran]
            deadlines = self.epoch + self.ks[:ran] * Ts_ns
            periods = np.diff(starts)
            return {"Ts_s": Ts,
                    "period_error_s": exact_stats(np.abs(periods - Ts_ns) / 1e9),
                    "period_s": exact_stats(periods / 1e9),
                    "lateness_s": exact_stats((starts - deadlines) / 1e9),
                    "work_s": exact_stats((ends - starts) / 1e9),
                    "deadline_misses": int(np.sum(ends > deadlines + Ts_ns))}
        if ran > self.folded:
            self._fold(ran - self.folded)
        return {"Ts_s": Ts, **{k: v.stats() for k, v in self.sums.items()}, "deadline_misses": self.misses}
