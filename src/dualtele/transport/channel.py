"""A node's receiving channels as arrays, and the compiled delivery and poll over them.

Per peer q of a node (in `topology.peers` order) a delay line of held messages, ordered by
release: `fifo` (a message is pushed behind the ones before it: the channel model never
releases it earlier) or `udp-like` (inserted by (release, arrival, configured delay, bytes),
the order a heap of those tuples pops them in). A plain model (a constant delay) is pushed
at arrival + delay without a call into the model; any other calls the model's `decide`
(network/model.py) at delivery, which loses, passes or duplicates the message.

`offer` is the delivery of one message; `poll` releases every message due, runs the
admission check and the channel's histograms on each (network/hist.py `release_bytes`), and
writes the newest admitted one into the node's received block. A message whose header and
size are right but whose values are not is named here (non-finite, or beyond the limit of
its first such value); one whose header or size is off goes to a small ring of rejected
bytes for the shell to name with the codec (messages/codec.py `decode`).

Arrays of one node (`ChannelArrays`): ci (per peer the integers CHANNEL_INTS), lq (per peer and
slot: release, arrival, configured delay, length), lb (the slots' bytes, `SLOT` bytes
past the peer's message size so that a longer one never looks well sized), adm (the
admission state, messages/validate.py ADMISSION_STATE), H/A/G (histograms), prefix, lim, netP/netS
(the model), rule, drops and their first-seen ordinals, the reject ring.
"""

from __future__ import annotations

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel
from dualtele.messages.validate import ADM, ADMITTED, CHECK, VERDICTS
from dualtele.network.hist import record_delivered, release_bytes
from dualtele.network.model import LS, decide
from dualtele.units import NONE

CHANNEL_INTS = Block("channel ints", (         # ci[q] (int64): peer q's line and counters
    Field("head", 1, "-", "the line's first slot"),
    Field("count", 1, "-", "messages held"),
    Field("fifo", 1, "-", "1: fifo ordering, 0: udp-like"),
    Field("plain", 1, "-", "1: a constant delay, no call into the model"),
    Field("base", 1, "ns", "the constant delay (plain)"),
    Field("size", 1, "bytes", "the peer's message size"),
    Field("nv", 1, "-", "values in the peer's message"),
    Field("rxcol", 1, "-", "the row's first column of the received block"),
    Field("received", 1, "-", "messages offered"),
    Field("accepted", 1, "-", "messages admitted"),
    Field("last_arr", 1, "ns", "the newest arrival"),
    Field("has_arr", 1, "-", "1: last_arr is set"),
    Field("with_err", 1, "-", "1: the per-message delay error is recorded"),
    Field("ord", 1, "-", "the ordinal of the last drop or reject first seen"),
    Field("rej", 1, "-", "rejected messages in the ring"),
    Field("rej_lost", 1, "-", "rejected messages counted, not named"),
    Field("window", 1, "ns", "a stamp further than this from its release is garbage"),
    Field("partial", 1, "-", "1: a poll stopped on a full ring goes on from here"),
    Field("acc0", 1, "-", "accepted at the start of the poll"),
))
LINE_SLOT = Block("line slot", (                 # lq[q, slot] (int64): a held message
    Field("rel", 1, "ns", "its release"),
    Field("arr", 1, "ns", "its arrival"),
    Field("ref", 1, "ns", "its configured delay"),
    Field("len", 1, "bytes", "its length"),
))
CI, LQ = CHANNEL_INTS.at, LINE_SLOT.at
SLOT_EXTRA = 8                  # bytes kept past a message's size
N_REJ = 16                      # rejected messages held for the shell to name
# drop counters per peer: admit's verdicts (index = verdict code), then non-finite, then per value "beyond"
D_NONFINITE = max(VERDICTS) + 1     # after admit's verdict codes
D_BEYOND = D_NONFINITE + 1


@kernel
def _key_gt(lq, lb, q, i, rel, arr, ref, buf):
    """Whether slot i's (release, arrival, configured delay, bytes) sorts after the given one."""
    e = lq[q, i]
    if e[LQ.rel] != rel:
        return e[LQ.rel] > rel
    if e[LQ.arr] != arr:
        return e[LQ.arr] > arr
    if e[LQ.ref] != ref:
        return e[LQ.ref] > ref
    n = min(e[LQ.len], lb.shape[2])
    m = min(buf.shape[0], lb.shape[2])
    for j in range(min(n, m)):
        if lb[q, i, j] != buf[j]:
            return lb[q, i, j] > buf[j]
    return e[LQ.len] > buf.shape[0]


@kernel
def _push(ci, lq, lb, q, rel, arr, ref, buf):
    cap = lq.shape[1]
    head, cnt = ci[q, CI.head], ci[q, CI.count]
    pos = cnt                                    # offset from the head
    if ci[q, CI.fifo] == 0:                      # by release: move later ones back one slot
        while pos > 0:
            prev = (head + pos - 1) % cap
            if not _key_gt(lq, lb, q, prev, rel, arr, ref, buf):
                break
            dst = (head + pos) % cap
            lq[q, dst] = lq[q, prev]
            lb[q, dst] = lb[q, prev]
            pos -= 1
    i = (head + pos) % cap
    lq[q, i, LQ.rel], lq[q, i, LQ.arr], lq[q, i, LQ.ref], lq[q, i, LQ.len] = rel, arr, ref, buf.shape[0]
    n = min(buf.shape[0], lb.shape[2])
    lb[q, i, :n] = buf[:n]
    ci[q, CI.count] = cnt + 1


@kernel
def offer(ci, lq, lb, netP, netS, q, buf, arrival_ns):
    """One message from peer q arriving at arrival_ns: the copies pushed (0: the model lost
    it), or -1 when the line has no room for two more (nothing done: grow it and offer again)."""
    if ci[q, CI.count] + 2 > lq.shape[1]:
        return -1
    ci[q, CI.received] += 1
    if ci[q, CI.plain] > 0:
        _push(ci, lq, lb, q, arrival_ns + ci[q, CI.base], arrival_ns, ci[q, CI.base], buf)
        n = 1
    else:
        if buf.shape[0] >= 24:                   # as network/model.py decide_message
            useq = buf[8:16].view(np.uint64)[0]
            seq = np.int64(useq) if useq < np.uint64(1 << 62) else np.int64(1 << 62)
            t_send = buf[16:24].view(np.int64)[0]
        else:
            seq, t_send = np.int64(0), arrival_ns
        st = netS[q]
        n = decide(netP[q], st, seq, t_send, arrival_ns)
        for c in range(n):
            _push(ci, lq, lb, q, st[LS.copy + 2 * c], arrival_ns, st[LS.copy + 1 + 2 * c], buf)
    if n > 0:
        ci[q, CI.last_arr] = arrival_ns
        ci[q, CI.has_arr] = 1
    return n


@kernel
def _drop(ci, drops, first, q, d):
    if drops[q, d] == 0:
        ci[q, CI.ord] += 1
        first[q, d] = ci[q, CI.ord]
    drops[q, d] += 1


@kernel
def _named_check(ci, drops, first, prefix, lim, rj, rjl, q, b):
    """A CHECK verdict: named here when only the values are off, else held for the codec
    (the caller has made sure the ring has room)."""
    nv = ci[q, CI.nv]
    if b.shape[0] == ci[q, CI.size]:
        ok = True
        for i in range(8):
            if b[i] != prefix[q, i]:
                ok = False
        if ok:
            v = b[24:].view(np.float64)
            for i in range(nv):
                if not np.isfinite(v[i]):
                    _drop(ci, drops, first, q, D_NONFINITE)
                    return
            for i in range(nv):
                if not abs(v[i]) <= lim[q, i]:
                    _drop(ci, drops, first, q, D_BEYOND + i)
                    return
    k = ci[q, CI.rej]
    ci[q, CI.ord] += 1
    n = min(b.shape[0], rj.shape[2])
    rj[q, k, :n] = b[:n]
    rjl[q, k, 0] = b.shape[0]
    rjl[q, k, 1] = ci[q, CI.ord]
    ci[q, CI.rej] = k + 1


@kernel
def poll(ci, lq, lb, adm, H, A, G, prefix, lim, rule, drops, first, rj, rjl, row, now_ns):
    """Release every held message due at now_ns, peer by peer (see the module's docstring).
    Returns False when the ring of rejected messages filled up before the poll was done: the
    caller names them (clears the ring) and polls again at the same time, which goes on
    where this one stopped."""
    cap = lq.shape[1]
    for q in range(ci.shape[0]):
        if ci[q, CI.partial] == 0:
            ci[q, CI.acc0] = ci[q, CI.accepted]
        nv = ci[q, CI.nv]
        c = ci[q, CI.rxcol]
        block = row[c:c + 1 + nv]
        li = lim[q, :nv]
        while ci[q, CI.count] > 0:
            i = ci[q, CI.head]
            e = lq[q, i]
            if e[LQ.rel] > now_ns:
                break
            if ci[q, CI.rej] >= rj.shape[1]:
                ci[q, CI.partial] = 1
                return False
            ci[q, CI.head] = i + 1 if i + 1 < cap else 0
            ci[q, CI.count] -= 1
            b = lb[q, i, :min(e[LQ.len], lb.shape[2])]
            code = release_bytes(b, prefix[q], li, adm[q], e[LQ.rel], e[LQ.arr], ci[q, CI.window], rule, block,
                                 H[q], A[q], G[q], e[LQ.ref], ci[q, CI.with_err] > 0)
            if code == ADMITTED:
                ci[q, CI.accepted] += 1
            elif code == CHECK:
                _named_check(ci, drops, first, prefix, lim, rj, rjl, q, b)
            else:
                _drop(ci, drops, first, q, code)
        ci[q, CI.partial] = 0
        if ci[q, CI.accepted] != ci[q, CI.acc0]:
            record_delivered(H[q], A[q], G[q], now_ns, adm[q, ADM.stamp])
    return True


@kernel
def links(ci, adm, arr, rel):
    """Per peer its newest arrival and newest accepted release [ns] (NONE before the first)."""
    for q in range(ci.shape[0]):
        arr[q] = ci[q, CI.last_arr] if ci[q, CI.has_arr] > 0 else NONE
        rel[q] = adm[q, ADM.release] if ci[q, CI.accepted] > 0 else NONE
