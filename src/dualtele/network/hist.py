"""Bounded per-channel statistics: fixed-bin log-linear histograms of signed nanosecond values
with exact counts, sums, minima and maxima, and the channel's gap records; one compiled pass
per released message (`record_release`, which also runs the admission check) and per poll
(`record_delivered`). Memory is fixed at start-up (a run of an hour takes what a run of a
second takes); the arrays are zero-filled lazily by the OS, so only the pages of the bins a
channel uses are ever touched.

Bins: |v| < 2048 ns in bins of 1 ns; above, 1024 bins per power of two (a bin spans less than
0.1 % of its values: 0.1 ms at 100 ms); |v| up to 2^36 ns (68 s), beyond counted in the last
bin (the exact maximum is kept apart). Negative values mirror the positive ones.
"""

from __future__ import annotations

import math

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel
from dualtele.messages.validate import ADM, ADMITTED, admit_bytes

SUB = 1024
E_MAX = 25
HALF = (E_MAX + 2) * SUB
NB = 2 * HALF
HIST_ROWS = Block("channel histograms", (      # the rows of H and A (int64)
    Field("delay", 1, "ns", "send to release, admitted"),
    Field("delay_err", 1, "ns", "the delay minus the configured delay, admitted"),
    Field("delivered", 1, "ns", "send to first use"),
    Field("delivered_err", 1, "ns", "delivered minus the configured delay"),
    Field("released", 1, "ns", "send to release, every plausible stamp"),
    Field("configured", 1, "ns", "the configured delay, every plausible stamp"),
))
HIST_STATS = Block("histogram stats", (        # a row of A (int64)
    Field("n", 1, "-", "values"),
    Field("sum", 1, "ns", "their sum"),
    Field("min", 1, "ns", "the least"),
    Field("max", 1, "ns", "the greatest"),
))
GAP_RECORD = Block("gap record", (             # G (int64)
    Field("last_rel", 1, "ns", "the last admitted message's release"),
    Field("max_gap", 1, "ns", "the longest release gap"),
    Field("last_seq", 1, "-", "unused"),
    Field("max_seq_gap", 1, "-", "the most sequence numbers skipped"),
    Field("ref", 1, "ns", "the last admitted message's configured delay (-1: none)"),
))
HR, HS, GR = HIST_ROWS.at, HIST_STATS.at, GAP_RECORD.at
I64_MAX = np.iinfo(np.int64).max
I64_MIN = np.iinfo(np.int64).min


@kernel
def bucket(v):
    """The bin of a signed value [ns]: an index into a row of NB."""
    a = -v if v < 0 else v
    if a < 0:                                      # -2^63 has no positive twin
        b = HALF - 1
    elif a < 2 * SUB:
        b = a
    else:
        e = math.frexp(float(a))[1] - 11          # a >> e lies in [1024, 2048)
        if e > E_MAX:
            b = HALF - 1
        else:
            m = a >> e
            if m >= 2 * SUB:                       # float rounding just below a power of two
                e += 1
                m = a >> e
            b = min(e * SUB + m, HALF - 1)
    return HALF - 1 - b if v < 0 else HALF + b


@kernel
def hist_add(H, A, h, v):
    H[h, bucket(v)] += 1
    A[h, HS.n] += 1
    A[h, HS.sum] += v
    if v < A[h, HS.min]:
        A[h, HS.min] = v
    if v > A[h, HS.max]:
        A[h, HS.max] = v


@kernel
def record_release(buf, prefix, lim, state, release_ns, arrival_ns, window_ns, rule, block, H, A, G, ref_ns,
                   with_error):
    """`release_bytes` for a bytes object."""
    return release_bytes(np.frombuffer(buf, np.uint8), prefix, lim, state, release_ns, arrival_ns, window_ns, rule,
                         block, H, A, G, ref_ns, with_error)


@kernel
def release_bytes(b, prefix, lim, state, release_ns, arrival_ns, window_ns, rule, block, H, A, G, ref_ns,
                  with_error):
    """One message out of the delay line: the admission check (messages/validate.py `admit`),
    then its send-to-release delay and configured delay (every message with a plausible stamp),
    and for an admitted one its delay, its error against the configured delay and the gaps
    since the one admitted before it (`with_error` False: no per-message error, as in netem
    mode, where the kernel's draw is not the model's). Returns admit's verdict."""
    last_seq = state.view(np.uint64)[ADM.seq]
    code = admit_bytes(b, prefix, lim, state, release_ns, arrival_ns, window_ns, rule, block)
    if b.shape[0] >= 24:
        t_send = b[16:24].view(np.int64)[0]
        age = release_ns - t_send
        if age < -window_ns or age > window_ns:    # a garbage stamp (dropped as such): not a delay
            return code
        hist_add(H, A, HR.released, release_ns - t_send)
        hist_add(H, A, HR.configured, ref_ns)
        if code == ADMITTED:
            hist_add(H, A, HR.delay, release_ns - t_send)
            if with_error:
                hist_add(H, A, HR.delay_err, release_ns - t_send - ref_ns)
            if A[HR.delay, HS.n] > 1:
                gap = release_ns - G[GR.last_rel]
                if gap > G[GR.max_gap]:
                    G[GR.max_gap] = gap
                skipped = np.int64(state.view(np.uint64)[ADM.seq] - last_seq) - 1
                if skipped > G[GR.max_seq_gap]:
                    G[GR.max_seq_gap] = skipped
            G[GR.last_rel] = release_ns
            G[GR.ref] = ref_ns if with_error else -1
    return code


@kernel
def record_delivered(H, A, G, now_ns, t_send_ns):
    """The newest admitted message of a poll, first used at now_ns."""
    hist_add(H, A, HR.delivered, now_ns - t_send_ns)
    if G[GR.ref] >= 0:
        hist_add(H, A, HR.delivered_err, now_ns - t_send_ns - G[GR.ref])


def new_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    H = np.zeros((HIST_ROWS.size, NB), dtype=np.int64)
    A = HIST_STATS.zeros(HIST_ROWS.size, dtype=np.int64)
    A[:, HS.min], A[:, HS.max] = I64_MAX, I64_MIN
    G = GAP_RECORD.zeros(dtype=np.int64)
    return H, A, G


# ------------------------------------------------------------------ reading them (Python)
def bin_edges() -> np.ndarray:
    """Lower edge [ns] of every bin of a row, and the upper edge of the last (NB + 1 values)."""
    b = np.arange(HALF, dtype=np.int64)
    lo = b.copy()
    big = b >= 2 * SUB
    e = b[big] // SUB - 1
    lo[big] = (b[big] - e * SUB) << e
    hi = lo + np.where(big, np.int64(1) << np.maximum(b // SUB - 1, 0), 1)
    neg = -hi[::-1]
    return np.concatenate([neg, lo, hi[-1:]])


EDGES = bin_edges()
