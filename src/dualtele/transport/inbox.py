"""A node's receiving side: per peer a delay line, the decoder, and latest-value-wins state.

Transports call `deliver(peer, arrival_ns, payload)` (from any one thread per peer); the node
loop calls `poll(now_ns)` once per tick, which writes the newest released message of every
peer into that peer's received block of the node's signal vector (`rx_<peer>_seq` and the
payload values, topology.py; zeros before a first message). Never falls back to an older
sample: a released message whose sequence number is not above the newest one accepted is
dropped and counted (duplicate or reordered). Per channel it keeps, for the timing
statistics, every accepted message's end-to-end delay (send stamp to release) and, for the
newest message of each poll, its delivered delay (send stamp to the tick that first used it).
A message is checked and stored by one compiled pass (messages/validate.py `admit`); the
codec is consulted only for the reason of a malformed one.
"""

from __future__ import annotations

from array import array
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from dualtele.messages.codec import HEADER, MAGIC, SENDER_IDS, VERSION, DecodeError, decode, kind_of
from dualtele.messages.admission import NO_RULE
from dualtele.messages.validate import ADMITTED, CHECK, N_STATE, S_RELEASE, S_SEQ, S_STAMP, VERDICTS, admit
from dualtele.topology import payload_size
from dualtele.transport.delay import DelayLine

STAMP_WINDOW_NS = 86_400 * 10**9   # a send stamp more than a day from its release is garbage


@dataclass
class PeerChannel:
    peer: str
    line: DelayLine
    block: np.ndarray                      # [seq, payload...]: the node's received block for this peer
    prefix: np.ndarray                     # the first 8 bytes every valid message of this peer has
    limits: np.ndarray                     # per payload value
    state: np.ndarray = field(default_factory=lambda: np.zeros(N_STATE, dtype=np.int64))   # the newest: S_*
    last_arrival_ns: int | None = None     # receiver clock of the newest delivery (the watchdog's input)
    received: int = 0
    accepted: int = 0
    drops: Counter = field(default_factory=Counter)
    delays_ns: array = field(default_factory=lambda: array("q"))      # compact: one int64 per message
    delivered_ns: array = field(default_factory=lambda: array("q"))

    @property
    def seq(self) -> int:
        """Sequence number of the newest accepted message (0: none yet)."""
        return int(self.state.view(np.uint64)[S_SEQ])

    @property
    def t_send_ns(self) -> int:
        return int(self.state[S_STAMP])

    @property
    def last_release_ns(self) -> int | None:
        return int(self.state[S_RELEASE]) if self.accepted else None


class Inbox:
    """`blocks`: per peer a view of the node's vector [rx_<peer>_seq, payload...] to write
    into (own arrays when None); `limits`: per sender the payload's magnitude limits
    (messages/validate.py), or None for the codec's finiteness check alone; `rule`: the
    admission rule (messages/admission.py), or None for none; `scheme`: the control scheme,
    whose messages the peers send (topology.py)."""

    def __init__(self, node: str, peer_delays_ns: dict[str, int], limits: dict | None = None,
                 blocks: dict[str, np.ndarray] | None = None, rule=None, scheme: str = "paper"):
        self.node = node
        self.limits = limits
        self.scheme = scheme
        self.rule = rule.params() if rule is not None else NO_RULE
        self.channels = {}
        for p, d in peer_delays_ns.items():
            n = payload_size(p, scheme)
            prefix = np.frombuffer(HEADER.pack(MAGIC, VERSION, kind_of(p, scheme), SENDER_IDS[p], 0, 0, 0)[:8], np.uint8)
            self.channels[p] = PeerChannel(p, DelayLine(d), blocks[p] if blocks else np.zeros(1 + n), prefix,
                                           limits[p] if limits else np.full(n, np.inf))
        self._chans = tuple(self.channels.values())

    def warm_up(self) -> None:
        """Load the compiled check before the clock starts (on copies)."""
        for ch in self._chans:
            admit(bytes(1), ch.prefix, ch.limits, ch.state.copy(), 0, 0, 0, self.rule, ch.block.copy())

    def deliver(self, peer: str, arrival_ns: int, payload: bytes) -> None:
        ch = self.channels.get(peer)
        if ch is None:
            return
        ch.received += 1
        ch.last_arrival_ns = arrival_ns
        ch.line.push(arrival_ns, payload)

    def poll(self, now_ns: int) -> None:
        for ch in self._chans:
            if ch.line.ready(now_ns):
                accepted = ch.accepted
                for release_ns, payload in ch.line.pop_ready(now_ns):
                    self._accept(ch, release_ns, payload)
                if ch.accepted != accepted:
                    ch.delivered_ns.append(now_ns - int(ch.state[S_STAMP]))

    def links(self) -> dict[str, tuple[int | None, int | None]]:
        """Per peer (last arrival, last accepted release) on the receiver's clock [ns], None
        before the first: what the safety watchdog judges staleness from."""
        return {p: (ch.last_arrival_ns, ch.last_release_ns) for p, ch in self.channels.items()}

    def dropped(self) -> int:
        return sum(sum(ch.drops.values()) for ch in self.channels.values())

    def _accept(self, ch: PeerChannel, release_ns: int, payload) -> None:
        if type(payload) is not bytes:
            payload = bytes(payload)
        code = admit(payload, ch.prefix, ch.limits, ch.state, release_ns, release_ns - ch.line.delay_ns,
                     STAMP_WINDOW_NS, self.rule, ch.block)
        if code == ADMITTED:
            ch.accepted += 1
            ch.delays_ns.append(release_ns - int(ch.state[S_STAMP]))
        elif code != CHECK:
            ch.drops[VERDICTS[code]] += 1
        else:                                     # the codec names what is wrong
            try:
                decode(payload, self.limits, ch.peer, self.scheme)
                reason = "invalid"                # (not reached: admit and the codec check alike)
            except DecodeError as e:
                reason = e.reason
            ch.drops[reason] += 1

    def delay_stats(self) -> dict[str, dict]:
        """Per incoming channel: count, mean/p50/p99/max of send-to-release delay [s], drops."""
        out = {}
        for p, ch in self.channels.items():
            d = np.asarray(ch.delays_ns, dtype=float) / 1e9
            stats = {"received": ch.received, "accepted": ch.accepted, "drops": dict(ch.drops)}
            if d.size:
                stats.update(mean=float(d.mean()), p50=float(np.percentile(d, 50)),
                             p99=float(np.percentile(d, 99)), max=float(d.max()))
            out[f"{p}->{self.node}"] = stats
        return out
