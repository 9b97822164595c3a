"""The channel model of one direction: for each message, from its sequence number and send
stamp alone, whether it is lost, whether it is duplicated, and each copy's delay; then its
release time under the link's ordering. One compiled kernel (`decide`) serves the lock-step
runner's delay lines and the process runner's shim alike (transport/delay.py).

Parameters are one flat float64 vector (LINK_PARAMS below, then the outage windows, then the delay
table of waypoint and CSV profiles: times, values [s]); the per-direction state (LINK_STATE, int64)
holds the key of the direction's random streams, the FIFO's last release times, the
Gilbert-Elliott chain's cursor and a ring of its recent states, the counts, and the
outcome of the last call (two arrays a call: each argument costs the caller ~80 ns).

The Gilbert-Elliott state of message n is the chain driven by the draws of messages 1..n (a
function of the seed and n, not of which messages arrived): the kernel advances a cursor over
the sequence numbers it has not seen (a gap of up to MAX_ADVANCE at once; a sequence number
further ahead, which only garbage has, leaves the chain where it is), and looks older ones up
in a ring of the last RING states (older still: the good state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.config import DIRECTIONS, base_dir_of, read_csv_samples
from dualtele.jit import kernel
from dualtele.network.rng import ST, mix64, normal, pareto_normal, uniform
from dualtele.topology import channel
from dualtele.units import seconds_to_ns

LINK_PARAMS = Block("link params", (           # P (float64), then the outages [t0, t1) in pairs, then the table
    Field("base", 1, "s", "the base delay"),
    Field("base_ns", 1, "ns", "the base delay"),
    Field("jitter", 1, "s", "the jitter's scale"),
    Field("dist", 1, "-", "the jitter's DIST_CODE (0: none; -1: none, a profile)"),
    Field("floor", 1, "s", "the least delay"),
    Field("profile", 1, "-", "PROF_*"),
    Field("s_off", 1, "s", "sine profile: offset"),
    Field("s_amp", 1, "s", "sine profile: amplitude"),
    Field("s_freq", 1, "Hz", "sine profile: frequency"),
    Field("s_phase", 1, "rad", "sine profile: phase"),
    Field("s_t0", 1, "s", "sine profile: start"),
    Field("s_t1", 1, "s", "sine profile: end (-1: none)"),
    Field("s_ramp", 1, "s", "sine profile: the amplitude's ramp-in"),
    Field("loss", 1, "-", "the independent loss probability"),
    Field("ge", 1, "-", "1: Gilbert-Elliott burst loss"),
    Field("pgb", 1, "-", "GE: P(good -> bad)"),
    Field("pbg", 1, "-", "GE: P(bad -> good)"),
    Field("lg", 1, "-", "GE: loss in the good state"),
    Field("lb", 1, "-", "GE: loss in the bad state"),
    Field("dup", 1, "-", "the duplication probability"),
    Field("fifo", 1, "-", "1: fifo ordering"),
    Field("measure", 1, "-", "1: measure only (netem mode)"),
    Field("nout", 1, "-", "the outage windows (from P_OUT)"),
    Field("nt", 1, "-", "the table's samples"),
    Field("tab", 1, "-", "the table's offset in P: times, then values [s]"),
))
LP = LINK_PARAMS.at
P_OUT = LINK_PARAMS.size        # the outage windows [t0, t1) in pairs; the table from P[LP.tab]
DIST_CODE = {"uniform": 1, "normal": 2, "pareto-normal": 3}
PROF_NONE, PROF_SINE, PROF_TABLE = 0, 1, 2

RING = 1024
MAX_ADVANCE = 1 << 20
LINK_STATE = Block("link state", (             # st (int64): a direction's state
    Field("last_rel", 1, "ns", "fifo: the last release"),
    Field("last_ref", 1, "ns", "fifo: the last reference release"),
    Field("ge_cursor", 1, "-", "the GE chain's last sequence number"),
    Field("ge_state", 1, "-", "the GE chain's state there (1: bad)"),
    Field("lost", 1, "-", "messages lost"),
    Field("duped", 1, "-", "messages duplicated"),
    Field("key", 1, "-", "the streams' key (uint64)"),
    Field("spare", 1, "-", "unused"),
    Field("ring", RING, "-", "the GE states of the last RING sequence numbers"),
    Field("copies", 1, "-", "decide's outcome: the copies"),
    Field("copy", 4, "ns", "per copy c: release at copy + 2 c, configured delay at copy + 1 + 2 c"),
))
LS = LINK_STATE.at


@kernel
def profile_s(P, t):
    """The base delay [s] at send time t [s]."""
    kind = int(P[LP.profile])
    if kind == PROF_NONE:
        return P[LP.base]
    if kind == PROF_SINE:
        tau = t - P[LP.s_t0]
        if tau < 0.0 or (P[LP.s_t1] >= 0.0 and t >= P[LP.s_t1]):
            return P[LP.s_off]
        amp = P[LP.s_amp]
        if P[LP.s_ramp] > 0.0:
            amp *= min(tau / P[LP.s_ramp], 1.0)
        return P[LP.s_off] + amp * math.sin(2.0 * math.pi * P[LP.s_freq] * tau + P[LP.s_phase])
    n = int(P[LP.nt])                     # table: linear in between, held at the ends
    a = int(P[LP.tab])
    tt = P[a:a + n]
    tv = P[a + n:a + 2 * n]
    if t <= tt[0]:
        return tv[0]
    if t >= tt[n - 1]:
        return tv[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if tt[mid] <= t:
            lo = mid
        else:
            hi = mid
    w = (t - tt[lo]) / (tt[hi] - tt[lo])
    return tv[lo] + w * (tv[hi] - tv[lo])


@kernel
def delay_ns(P, key, seq, t, copy):
    """One copy's delay [ns]: base (or profile) + jitter, at least the floor."""
    dist = int(P[LP.dist])
    if dist == 0 and int(P[LP.profile]) == PROF_NONE:
        return np.int64(P[LP.base_ns])     # constant: exactly the nanoseconds of `delays`
    d = profile_s(P, t)
    s = (ST.dup_jitter - ST.jitter) * copy     # the duplicate draws from streams of its own (dup_jitter, ...)
    if dist == 1:
        d += P[LP.jitter] * (2.0 * uniform(key, seq, ST.jitter + s) - 1.0)
    elif dist == 2:
        d += P[LP.jitter] * normal(key, seq, ST.jitter + s, ST.jitter2 + s)
    elif dist == 3:
        d += P[LP.jitter] * pareto_normal(key, seq, ST.jitter + s, ST.jitter2 + s, ST.tail + s)
    d = max(d, P[LP.floor], 0.0)
    return np.int64(round(d * 1e9))


@kernel
def ge_bad(P, key, st, seq):
    """Whether the Gilbert-Elliott chain is in its bad state at message `seq`."""
    cur = st[LS.ge_cursor]
    if seq <= cur:
        if cur - seq < RING:
            return st[LS.ring + (seq & (RING - 1))] == 1
        return False
    if seq - cur > MAX_ADVANCE:
        return st[LS.ge_state] == 1
    state = st[LS.ge_state]
    for n in range(cur + 1, seq + 1):
        u = uniform(key, n, ST.ge)
        if state == 0:
            if u < P[LP.pgb]:
                state = 1
        elif u < P[LP.pbg]:
            state = 0
        st[LS.ring + (n & (RING - 1))] = state
    st[LS.ge_cursor] = seq
    st[LS.ge_state] = state
    return state == 1


@kernel
def lost(P, key, st, seq, t):
    out = False
    for i in range(int(P[LP.nout])):
        if P[P_OUT + 2 * i] <= t < P[P_OUT + 2 * i + 1]:
            out = True
    if P[LP.loss] > 0.0 and uniform(key, seq, ST.loss) < P[LP.loss]:
        out = True
    if P[LP.ge] > 0.0:                     # the chain moves whether or not the message is lost
        p = P[LP.lb] if ge_bad(P, key, st, seq) else P[LP.lg]
        if p > 0.0 and uniform(key, seq, ST.ge_loss) < p:
            out = True
    return out


@kernel
def decide(P, st, seq, t_send_ns, arrival_ns):
    """The fate of one message: returns the number of copies to release (0: lost, 1, 2:
    duplicated) and writes st[LS.copy + 2c] = copy c's release [ns], st[LS.copy + 1 + 2c] = its
    configured delay [ns] (the release it would have on a zero-latency transport, minus the send stamp:
    the reference the measured delays are compared with). Measure-only (netem mode): one
    copy, released at its arrival; the reference is still the model's own draw."""
    key = st.view(np.uint64)[LS.key]
    t = t_send_ns * 1e-9
    gone = lost(P, key, st, seq, t)
    measure = P[LP.measure] > 0.0
    if gone and not measure:
        st[LS.lost] += 1
        return 0
    n = 1
    if not measure and P[LP.dup] > 0.0 and uniform(key, seq, ST.dup) < P[LP.dup]:
        n = 2
        st[LS.duped] += 1
    fifo = P[LP.fifo] > 0.0
    for c in range(n):
        d = delay_ns(P, key, seq, t, c)
        rel = arrival_ns if measure else arrival_ns + d
        ref = t_send_ns + d
        if fifo:
            if not measure and rel < st[LS.last_rel]:
                rel = st[LS.last_rel]
            if ref < st[LS.last_ref]:
                ref = st[LS.last_ref]
            st[LS.last_rel] = rel
            st[LS.last_ref] = ref
        st[LS.copy + 2 * c] = rel
        st[LS.copy + 1 + 2 * c] = ref - t_send_ns
    st[LS.copies] = n
    return n


@kernel
def decide_message(P, st, buf, arrival_ns):
    """`decide` for an encoded message: its sequence number and send stamp read from the
    header (messages/codec.py); one too short to have them (garbage, which the admission
    check then names) counts as sequence 0 sent at its arrival."""
    b = np.frombuffer(buf, np.uint8)
    if b.shape[0] >= 24:
        useq = b[8:16].view(np.uint64)[0]
        seq = np.int64(useq) if useq < np.uint64(1 << 62) else np.int64(1 << 62)
        t_send = b[16:24].view(np.int64)[0]
    else:
        seq, t_send = np.int64(0), arrival_ns
    return decide(P, st, seq, t_send, arrival_ns)


# ------------------------------------------------------------------ from the config
def direction_seed(seed: int, index: int) -> np.uint64:
    """The key of a direction's streams: `timing.seed` and the direction's index, mixed."""
    with np.errstate(over="ignore"):
        k = np.uint64(mix64(np.uint64(seed & 0xFFFFFFFFFFFFFFFF) ^ np.uint64(0x6E6574776F726B00)))   # "network"
        return np.uint64(mix64(k + np.uint64(index + 1) * np.uint64(0x9E3779B97F4A7C15)))


@dataclass
class LinkModel:
    """A direction's packed model. `plain`: a constant delay of `base_ns`, nothing else
    (the kernel is then never called: today's delay line exactly)."""
    P: np.ndarray
    key: np.uint64
    plain: bool
    base_ns: int
    fifo: bool
    source: str           # where it came from: "delays.d1", "network.all", ...
    summary: dict         # the configured model, for the reports

    def new_state(self) -> np.ndarray:
        st = LINK_STATE.zeros(dtype=np.int64)
        st.view(np.uint64)[LS.key] = self.key
        return st


def constant_model(delay_ns: int, source: str = "constant") -> LinkModel:
    P = np.zeros(P_OUT)
    P[LP.base], P[LP.base_ns], P[LP.fifo] = delay_ns * 1e-9, delay_ns, 1.0
    return LinkModel(P, np.uint64(0), True, int(delay_ns), True, source,
                     {"kind": "constant", "delay_s": delay_ns * 1e-9, "source": source})


def link_model(cfg, sender: str, receiver: str, measure_only: bool = False) -> LinkModel:
    """The model of the direction sender -> receiver from `cfg.network` and `cfg.delays`."""
    ch = channel(sender, receiver).name
    base = cfg.base_delay(sender, receiver)
    lk, key = cfg.network.link(sender, receiver)
    if lk is None or (lk.plain and not measure_only):
        return constant_model(seconds_to_ns(base), f"delays.{ch}" if lk is None else f"network.{key}")
    d, loss = lk.delay, lk.loss
    P = np.zeros(P_OUT + 2 * len(loss.outages))
    P[LP.base], P[LP.base_ns] = base, seconds_to_ns(base)
    P[LP.jitter], P[LP.dist], P[LP.floor] = d.jitter, (DIST_CODE[d.distribution] if d.jitter > 0 else 0), d.floor
    tt, tv = np.zeros(1), np.zeros(1)
    if d.profile is not None:
        p = d.profile
        if p.kind == "sine":
            P[LP.profile] = PROF_SINE
            P[[LP.s_off, LP.s_amp, LP.s_freq, LP.s_phase, LP.s_t0, LP.s_ramp]] = (p.offset, p.amplitude, p.freq,
                                                                                 p.phase, p.t0, p.ramp)
            P[LP.s_t1] = -1.0 if p.t1 is None else p.t1
        else:
            P[LP.profile] = PROF_TABLE
            if p.kind == "waypoints":
                pts = np.asarray(p.points, dtype=float)
                tt, tv = pts[:, 0].copy(), pts[:, 1].copy()
            else:
                tt, tv = read_csv_samples(p, base_dir_of(cfg))
        if P[LP.dist] == 0:
            P[LP.dist] = -1            # not constant: the kernel evaluates the profile (no jitter)
    P[LP.loss] = loss.p
    if loss.burst is not None:
        b = loss.burst
        P[[LP.ge, LP.pgb, LP.pbg, LP.lg, LP.lb]] = (1.0, b.p_gb, b.p_bg, b.loss_good, b.loss_bad)
    P[LP.dup], P[LP.fifo], P[LP.measure] = lk.duplicate, float(lk.ordering == "fifo"), float(measure_only)
    P[LP.nout] = len(loss.outages)
    for i, (t0, t1) in enumerate(loss.outages):
        P[P_OUT + 2 * i], P[P_OUT + 2 * i + 1] = t0, t1
    index = DIRECTIONS.index((sender, receiver))
    summary = {"kind": "model", "source": f"network.{key}", **lk.model_dump(mode="json")}
    summary["delay"]["base"] = base
    P[LP.nt], P[LP.tab] = len(tt), len(P)
    P = np.concatenate([P, np.asarray(tt, dtype=float), np.asarray(tv, dtype=float)])
    return LinkModel(P, direction_seed(cfg.timing.seed, index), False, int(P[LP.base_ns]), lk.ordering == "fifo",
                     f"network.{key}", summary)
