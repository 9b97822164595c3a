"""A node's receiving side: per peer the delay shim (the channel model in front of a delay
line), the admission check, and latest-value-wins state.

Transports call `deliver(peer, arrival_ns, payload)` (from any one thread per peer); the node
loop calls `poll(now_ns)` once per tick, which writes the newest released message of every
peer into that peer's received block of the node's signal vector (`rx_<peer>_seq` and the
payload values, topology.py; zeros before a first message). Never falls back to an older
sample: a released message whose sequence number is not above the newest one accepted is
dropped and counted (duplicate or reordered). A message the channel model loses never
reaches the line and does not count as an arrival for the watchdog (it looks lost, as it is).

Per channel the timing statistics are bounded (network/hist.py): histograms with exact
counts of every accepted message's send-to-release delay and its error against the
configured delay, of the delivered delay (send stamp to the tick that first used it) of the
newest message of each poll, and of every released message's delay against the model's;
the longest gaps. A message is checked, stored and counted by one compiled pass.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from dualtele.messages.codec import HEADER, MAGIC, SENDER_IDS, VERSION, DecodeError, decode, kind_of
from dualtele.messages.admission import NO_RULE
from dualtele.messages.validate import ADMITTED, CHECK, N_STATE, S_RELEASE, S_SEQ, S_STAMP, VERDICTS
from dualtele.network.hist import G_LAST_REL, new_arrays, record_delivered, record_release
from dualtele.network.model import LinkModel
from dualtele.topology import payload_size
from dualtele.transport.delay import Shim, as_model

STAMP_WINDOW_NS = 86_400 * 10**9   # a send stamp more than a day from its release is garbage


@dataclass
class PeerChannel:
    peer: str
    line: Shim                             # the channel model and its delay line
    block: np.ndarray                      # [seq, payload...]: the node's received block for this peer
    prefix: np.ndarray                     # the first 8 bytes every valid message of this peer has
    limits: np.ndarray                     # per payload value
    state: np.ndarray = field(default_factory=lambda: np.zeros(N_STATE, dtype=np.int64))   # the newest: S_*
    last_arrival_ns: int | None = None     # receiver clock of the newest delivery (the watchdog's input)
    received: int = 0
    accepted: int = 0
    drops: Counter = field(default_factory=Counter)
    H: np.ndarray = None                   # histograms, accumulators, gaps (network/hist.py)
    A: np.ndarray = None
    G: np.ndarray = None

    def __post_init__(self) -> None:
        self.H, self.A, self.G = new_arrays()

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

    @property
    def last_delay_ns(self) -> int | None:
        """Send-to-release delay of the newest accepted message."""
        return int(self.G[G_LAST_REL] - self.state[S_STAMP]) if self.accepted else None


class Inbox:
    """`blocks`: per peer a view of the node's vector [rx_<peer>_seq, payload...] to write
    into (own arrays when None); `limits`: per sender the payload's magnitude limits
    (messages/validate.py), or None for the codec's finiteness check alone; `rule`: the
    admission rule (messages/admission.py), or None for none; `peer_models`: per peer its
    link model (network/model.py) or a constant delay [ns]; `with_error`: record each
    message's error against the model's delay (False in netem mode, where the kernel draws);
    `scheme`: the control scheme, whose messages the peers send (topology.py)."""

    def __init__(self, node: str, peer_models: dict[str, LinkModel | int], limits: dict | None = None,
                 blocks: dict[str, np.ndarray] | None = None, rule=None, with_error: bool = True,
                 scheme: str = "paper"):
        self.node = node
        self.limits = limits
        self.scheme = scheme
        self.rule = rule.params() if rule is not None else NO_RULE
        self.channels = {}
        self.with_error = with_error
        for p, d in peer_models.items():
            n = payload_size(p, scheme)
            prefix = np.frombuffer(HEADER.pack(MAGIC, VERSION, kind_of(p, scheme), SENDER_IDS[p], 0, 0, 0)[:8], np.uint8)
            self.channels[p] = PeerChannel(p, Shim(as_model(d)), blocks[p] if blocks else np.zeros(1 + n), prefix,
                                           limits[p] if limits else np.full(n, np.inf))
        self._chans = tuple(self.channels.values())

    def warm_up(self) -> None:
        """Load the compiled check before the clock starts (on copies)."""
        for ch in self._chans:
            H, A, G = new_arrays()
            record_release(bytes(1), ch.prefix, ch.limits, ch.state.copy(), 0, 0, 0, self.rule, ch.block.copy(),
                           H, A, G, 0, True)
            record_delivered(H, A, G, 0, 0)
            if not ch.line.model.plain:
                Shim(ch.line.model).offer(0, bytes(1))

    def deliver(self, peer: str, arrival_ns: int, payload: bytes) -> None:
        ch = self.channels.get(peer)
        if ch is None:
            return
        ch.received += 1
        if ch.line.offer(arrival_ns, payload):
            ch.last_arrival_ns = arrival_ns

    def poll(self, now_ns: int) -> None:
        for ch in self._chans:
            if ch.line.ready(now_ns):
                accepted = ch.accepted
                for release_ns, (arrival_ns, ref_ns, payload) in ch.line.pop_ready(now_ns):
                    self._accept(ch, release_ns, arrival_ns, ref_ns, payload)
                if ch.accepted != accepted:
                    record_delivered(ch.H, ch.A, ch.G, now_ns, ch.state[S_STAMP])

    def links(self) -> dict[str, tuple[int | None, int | None]]:
        """Per peer (last arrival, last accepted release) on the receiver's clock [ns], None
        before the first: what the safety watchdog judges staleness from."""
        return {p: (ch.last_arrival_ns, ch.last_release_ns) for p, ch in self.channels.items()}

    def dropped(self) -> int:
        return sum(sum(ch.drops.values()) for ch in self.channels.values())

    def _accept(self, ch: PeerChannel, release_ns: int, arrival_ns: int, ref_ns: int, payload) -> None:
        if type(payload) is not bytes:
            payload = bytes(payload)
        code = record_release(payload, ch.prefix, ch.limits, ch.state, release_ns, arrival_ns, STAMP_WINDOW_NS,
                              self.rule, ch.block, ch.H, ch.A, ch.G, ref_ns, self.with_error)
        if code == ADMITTED:
            ch.accepted += 1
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
        """Per incoming channel `<peer>-><node>`: counts, drops, the delay figures and the
        network part (io/channels.py `channel_record`)."""
        from dualtele.io.channels import channel_record
        return {f"{p}->{self.node}": channel_record(ch) for p, ch in self.channels.items()}
