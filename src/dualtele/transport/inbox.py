"""A node's receiving side: per peer the delay shim (the channel model in front of a delay
line), the admission check, and latest-value-wins state — a facade over the arrays and
compiled passes of transport/channel.py.

Transports call `deliver(peer, arrival_ns, payload)`; the node loop polls once per tick (the
compiled node step, runtime/step.py, or `poll(now_ns)` here), which writes the newest
released message of every peer into that peer's received block of the node's signal vector
(`rx_<peer>_seq` and the payload values, topology.py; zeros before a first message). Never
falls back to an older sample: a released message whose sequence number is not above the
newest one accepted is dropped and counted (duplicate or reordered). A message the channel
model loses never reaches the line and does not count as an arrival for the watchdog.

Per channel the timing statistics are bounded (network/hist.py): histograms with exact
counts of every accepted message's send-to-release delay and its error against the
configured delay, of the delivered delay (send stamp to the tick that first used it) of the
newest message of each poll, and of every released message's delay against the model's;
the longest gaps. Drops are counted per reason: the compiled pass names the verdicts of the
admission check and values beyond their limits; a message whose header or size is off is
named by the codec here, from its bytes (`drain`).
"""

from __future__ import annotations

import threading
from collections import Counter

import numpy as np

from dualtele.messages.admission import NO_RULE
from dualtele.messages.codec import HEADER, MAGIC, SENDER_IDS, VERSION, DecodeError, decode, kind_of
from dualtele.messages.validate import ADM, ADMISSION_STATE, VERDICTS
from dualtele.network.hist import GR, new_arrays
from dualtele.network.model import LinkModel, constant_model
from dualtele.topology import layout, payload_size
from dualtele.transport import channel as C

STAMP_WINDOW_NS = 86_400 * 10**9   # a send stamp more than a day from its release is garbage
CAPACITY = 64                      # a line's first capacity (it grows as messages are held)


def as_model(d) -> LinkModel:
    """A LinkModel as given, or a constant delay [ns] as one."""
    return d if isinstance(d, LinkModel) else constant_model(int(d))


class ChannelArrays:
    """The arrays of a node's channels (transport/channel.py), one row per peer."""

    def __init__(self, node: str, models: list[LinkModel], sizes: list[int], limits: list[np.ndarray],
                 prefixes: list[np.ndarray], rxcols: list[int], rule: np.ndarray, with_error: bool,
                 capacity: int = CAPACITY):
        nq, nv = len(models), max(sizes)
        slot = HEADER.size + 8 * nv + C.SLOT_EXTRA
        self.ci = C.CHANNEL_INTS.zeros(nq, dtype=np.int64)
        self.lq = C.LINE_SLOT.zeros(nq, capacity, dtype=np.int64)
        self.lb = np.zeros((nq, capacity, slot), np.uint8)
        self.adm = ADMISSION_STATE.zeros(nq, dtype=np.int64)
        H0, A0, G0 = new_arrays()                                        # one channel's, for the shapes
        self.H = np.zeros((nq,) + H0.shape, np.int64)                    # zero pages: touched lazily
        self.A = np.repeat(A0[None], nq, axis=0)
        self.G = np.zeros((nq,) + G0.shape, np.int64)
        self.prefix = np.stack(prefixes).astype(np.uint8)
        self.lim = np.full((nq, nv), np.inf)
        width = max(len(m.P) for m in models)
        self.netP = np.zeros((nq, width))
        self.netS = np.stack([m.new_state() for m in models])
        self.rule = np.asarray(rule, np.int64)
        self.drops = np.zeros((nq, C.D_BEYOND + nv), np.int64)
        self.first = np.zeros_like(self.drops)
        self.rj = np.zeros((nq, C.N_REJ, slot), np.uint8)
        self.rjl = np.zeros((nq, C.N_REJ, 2), np.int64)
        for q, m in enumerate(models):
            ci = self.ci[q]
            ci[C.CI.fifo], ci[C.CI.plain], ci[C.CI.base] = m.fifo, m.plain, m.base_ns
            ci[C.CI.size], ci[C.CI.nv], ci[C.CI.rxcol] = HEADER.size + 8 * sizes[q], sizes[q], rxcols[q]
            ci[C.CI.with_err], ci[C.CI.window] = with_error, STAMP_WINDOW_NS
            self.lim[q, :sizes[q]] = limits[q]
            self.netP[q, :len(m.P)] = m.P

    def kernel_args(self) -> tuple:
        """The arrays in the order of transport/channel.py `poll`'s first arguments, then the
        model's (netP, netS: `offer`'s)."""
        return (self.ci, self.lq, self.lb, self.adm, self.H, self.A, self.G, self.prefix, self.lim, self.rule,
                self.drops, self.first, self.rj, self.rjl, self.netP, self.netS)

    def grow(self) -> None:
        """Twice the room in every line, the held messages kept in their order."""
        nq, cap, _ = self.lq.shape
        lq = C.LINE_SLOT.zeros(nq, 2 * cap, dtype=np.int64)
        lb = np.zeros((nq, 2 * cap, self.lb.shape[2]), np.uint8)
        for q in range(nq):
            idx = (self.ci[q, C.CI.head] + np.arange(self.ci[q, C.CI.count])) % cap
            lq[q, :len(idx)], lb[q, :len(idx)] = self.lq[q, idx], self.lb[q, idx]
            self.ci[q, C.CI.head] = 0
        self.lq, self.lb = lq, lb


class Line:
    """What a channel's delay line reports (its model, what it holds, lost, duplicated)."""

    def __init__(self, arrays: ChannelArrays, q: int, model: LinkModel):
        self._a, self.q, self.model = arrays, q, model
        self.delay_ns = model.base_ns

    def __len__(self) -> int:
        return int(self._a.ci[self.q, C.CI.count])

    @property
    def lost(self) -> int:
        from dualtele.network.model import LS
        return int(self._a.netS[self.q, LS.lost])

    @property
    def duplicated(self) -> int:
        from dualtele.network.model import LS
        return int(self._a.netS[self.q, LS.duped])


class PeerChannel:
    """One incoming channel's view: counters, the newest accepted message, the histograms."""

    def __init__(self, inbox: "Inbox", q: int, peer: str, model: LinkModel, limits: np.ndarray, kinds):
        a = inbox.arrays
        self.inbox, self.q, self.peer, self.limits, self.kinds = inbox, q, peer, limits, kinds
        self.line = Line(a, q, model)
        c = int(a.ci[q, C.CI.rxcol])
        self.block = inbox.row[c:c + 1 + len(limits)]
        self.prefix = a.prefix[q]
        self.state = a.adm[q]
        self.H, self.A, self.G = a.H[q], a.A[q], a.G[q]
        self.named: dict[str, list[int]] = {}        # reason -> [first ordinal, count], named by the codec

    @property
    def received(self) -> int:
        return int(self.inbox.arrays.ci[self.q, C.CI.received])

    @property
    def accepted(self) -> int:
        return int(self.inbox.arrays.ci[self.q, C.CI.accepted])

    @property
    def last_arrival_ns(self) -> int | None:
        ci = self.inbox.arrays.ci[self.q]
        return int(ci[C.CI.last_arr]) if ci[C.CI.has_arr] else None

    @property
    def drops(self) -> Counter:
        """Drops per reason, in the order each reason first occurred."""
        self.inbox.drain()
        a = self.inbox.arrays
        got: dict[str, list[int]] = {k: list(v) for k, v in self.named.items()}
        for d in np.flatnonzero(a.drops[self.q]):
            reason = (VERDICTS[d] if d < C.D_NONFINITE else "nonfinite" if d == C.D_NONFINITE
                      else f"absurd_{self.kinds[d - C.D_BEYOND]}")
            f, n = int(a.first[self.q, d]), int(a.drops[self.q, d])
            if reason in got:
                got[reason] = [min(got[reason][0], f), got[reason][1] + n]
            else:
                got[reason] = [f, n]
        return Counter({r: v[1] for r, v in sorted(got.items(), key=lambda kv: kv[1][0])})

    @property
    def seq(self) -> int:
        """Sequence number of the newest accepted message (0: none yet)."""
        return int(self.state.view(np.uint64)[ADM.seq])

    @property
    def t_send_ns(self) -> int:
        return int(self.state[ADM.stamp])

    @property
    def last_release_ns(self) -> int | None:
        return int(self.state[ADM.release]) if self.accepted else None

    @property
    def last_delay_ns(self) -> int | None:
        """Send-to-release delay of the newest accepted message."""
        return int(self.G[GR.last_rel] - self.state[ADM.stamp]) if self.accepted else None


class Inbox:
    """`limits`: per sender the payload's magnitude limits (messages/validate.py), or None
    for the codec's finiteness check alone; `rule`: the admission rule
    (messages/admission.py), or None for none; `peer_models`: per peer its link model
    (network/model.py) or a constant delay [ns]; `with_error`: record each message's error
    against the model's delay (False in netem mode, where the kernel draws); `scheme`: the
    control scheme, whose messages the peers send (topology.py); `row`, `rxcols`: the node's
    signal vector and per peer the column of its received block (own arrays when None)."""

    def __init__(self, node: str, peer_models: dict[str, LinkModel | int], limits: dict | None = None,
                 rule=None, with_error: bool = True, scheme: str = "paper", row: np.ndarray | None = None,
                 rxcols: list[int] | None = None):
        self.node = node
        self.limits = limits
        self.scheme = scheme
        self.with_error = with_error
        peers = list(peer_models)
        models = [as_model(d) for d in peer_models.values()]
        sizes = [payload_size(p, scheme) for p in peers]
        lims = [limits[p] if limits else np.full(n, np.inf) for p, n in zip(peers, sizes)]
        prefixes = [np.frombuffer(HEADER.pack(MAGIC, VERSION, kind_of(p, scheme), SENDER_IDS[p], 0, 0, 0)[:8], np.uint8)
                    for p in peers]
        if row is None:
            rxcols = list(np.cumsum([0] + [1 + n for n in sizes])[:-1])
            row = np.zeros(sum(1 + n for n in sizes))
        self.row = row
        self.arrays = ChannelArrays(node, models, sizes, lims, prefixes, rxcols,
                                    rule.params() if rule is not None else NO_RULE, with_error)
        self.peers = tuple(peers)
        self._q = {p: q for q, p in enumerate(peers)}
        self.channels = {p: PeerChannel(self, q, p, models[q], lims[q], layout(p, scheme).limits)
                         for q, p in enumerate(peers)}
        self.lock = threading.Lock()      # a transport thread's delivery against the loop's poll (a line may grow)
        self._arr = np.zeros(len(peers), np.int64)
        self._rel = np.zeros(len(peers), np.int64)

    @property
    def rule(self) -> np.ndarray:
        """The admission rule's parameters (messages/admission.py; zeros: no rule)."""
        return self.arrays.rule

    @rule.setter
    def rule(self, params) -> None:
        self.arrays.rule[:] = params

    def warm_up(self) -> None:
        """Load the compiled delivery and poll before the clock starts (on copies)."""
        a = self.arrays
        cp = [np.zeros(x.shape, x.dtype) for x in a.kernel_args()]    # blank, untouched pages: nothing to release
        C.offer(cp[0], cp[1], cp[2], a.netP, a.netS.copy(), 0, np.zeros(1, np.uint8), 0)
        C.poll(*cp[:14], self.row.copy(), 0)
        C.links(a.ci, a.adm, self._arr, self._rel)

    def deliver(self, peer: str, arrival_ns: int, payload) -> None:
        q = self._q.get(peer)
        if q is None:
            return
        buf = np.frombuffer(payload, np.uint8)
        if not buf.flags.writeable:
            buf = buf.copy()     # one compiled offer, the fast path's (bytes would need a read-only twin)
        a = self.arrays
        with self.lock:
            while C.offer(a.ci, a.lq, a.lb, a.netP, a.netS, q, buf, arrival_ns) < 0:
                a.grow()

    def poll(self, now_ns: int) -> None:
        with self.lock:
            while not C.poll(*self.arrays.kernel_args()[:14], self.row, now_ns):
                self.drain()
        self.drain()

    def drain(self) -> None:
        """Name the rejected messages the compiled poll held (header or size off) with the codec."""
        a = self.arrays
        for q in np.flatnonzero(a.ci[:, C.CI.rej]):
            ch = self.channels[self.peers[q]]
            for k in range(int(a.ci[q, C.CI.rej])):
                n, order = int(a.rjl[q, k, 0]), int(a.rjl[q, k, 1])
                b = a.rj[q, k, :n].tobytes() if n <= a.rj.shape[2] else a.rj[q, k, :HEADER.size].tobytes()
                try:
                    decode(b, self.limits, ch.peer, self.scheme)
                    reason = "invalid"                # (not reached: the compiled check and the codec agree)
                except DecodeError as e:
                    reason = e.reason
                got = ch.named.setdefault(reason, [order, 0])
                got[1] += 1
            a.ci[q, C.CI.rej] = 0
            lost = int(a.ci[q, C.CI.rej_lost])
            if lost:
                ch.named.setdefault("invalid", [int(a.ci[q, C.CI.ord]), 0])[1] += lost
                a.ci[q, C.CI.rej_lost] = 0

    def links(self) -> dict[str, tuple[int | None, int | None]]:
        """Per peer (last arrival, last accepted release) on the receiver's clock [ns], None
        before the first: what the safety watchdog judges staleness from."""
        return {p: (ch.last_arrival_ns, ch.last_release_ns) for p, ch in self.channels.items()}

    def link_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The same as two arrays (units.py NONE before the first)."""
        C.links(self.arrays.ci, self.arrays.adm, self._arr, self._rel)
        return self._arr, self._rel

    def dropped(self) -> int:
        return sum(sum(ch.drops.values()) for ch in self.channels.values())

    def delay_stats(self) -> dict[str, dict]:
        """Per incoming channel `<peer>-><node>`: counts, drops, the delay figures and the
        network part (io/channels.py `channel_record`)."""
        from dualtele.io.channels import channel_record
        return {f"{p}->{self.node}": channel_record(ch) for p, ch in self.channels.items()}
