"""The delay shim: per channel and direction a delay line that applies the channel model
(network/model.py) to each arriving message and releases it when its time comes.

`DelayLine` holds items until their release time: in order of arrival (`fifo`: a release is
never before the one pushed ahead of it) or in order of release (`udp-like`: a later message
with a shorter delay overtakes). `Shim` puts a link model in front of it: a message is lost,
passed once, or duplicated, each copy with its own delay, from the message's sequence number
and send stamp alone. A plain model (a constant delay, nothing else: `delays` alone) is
today's line exactly, without a call into the model.

Thread-safe for one producer (a transport thread calling push) and one consumer (the node
loop calling pop_ready): deque append/popleft and heapq's push and pop are each one C call
under the GIL; a push between the consumer's look at the heap's head and its pop can only
put an earlier release first, which is then due as well.
"""

from __future__ import annotations

import heapq
from collections import deque
from typing import Any


from dualtele.config import Delays
from dualtele.network.model import LS, LinkModel, constant_model, decide_message
from dualtele.topology import channel
from dualtele.units import seconds_to_ns  # noqa: F401  (re-exported: the runners import it from here)

class DelayLine:
    """Items held until arrival + delay (`delay_ns`, or the release given to `push_at`)."""

    def __init__(self, delay_ns: int = 0, ordering: str = "fifo"):
        if delay_ns < 0:
            raise ValueError("delay must be >= 0")
        if ordering not in ("fifo", "udp-like"):
            raise ValueError(f"ordering {ordering!r}")
        self.delay_ns = int(delay_ns)
        self.fifo = ordering == "fifo"
        self._q: deque[tuple[int, Any]] = deque()
        self._heap: list = []

    def push(self, arrival_ns: int, item: Any) -> None:
        self.push_at(arrival_ns + self.delay_ns, item)

    def push_at(self, release_ns: int, item: Any) -> None:
        if self.fifo:
            self._q.append((release_ns, item))
        else:          # items compare (ints, then bytes): equal releases leave in a fixed order
            heapq.heappush(self._heap, (release_ns, item))

    def ready(self, now_ns: int) -> bool:
        if self.fifo:
            q = self._q
            return bool(q) and q[0][0] <= now_ns
        h = self._heap
        return bool(h) and h[0][0] <= now_ns

    def pop_ready(self, now_ns: int) -> list[tuple[int, Any]]:
        """All items whose release time is <= now, in release order, as (release_ns, item)."""
        out = []
        if self.fifo:
            q = self._q
            while q and q[0][0] <= now_ns:
                out.append(q.popleft())
            return out
        h, pop = self._heap, heapq.heappop
        while h and h[0][0] <= now_ns:
            out.append(pop(h))
        return out

    def __len__(self) -> int:
        return len(self._q) + len(self._heap)


class Shim:
    """A link model in front of a delay line. `offer(arrival_ns, payload)` -> copies pushed
    (0: the model lost it); items are (arrival_ns, configured_delay_ns, payload)."""

    def __init__(self, model: LinkModel):
        self.model = model
        self.line = DelayLine(model.base_ns if model.plain else 0, "fifo" if model.fifo else "udp-like")
        self.delay_ns = model.base_ns          # the constant part (what the plain line adds)
        self.state = model.new_state()

    def offer(self, arrival_ns: int, payload) -> int:
        m = self.model
        if m.plain:
            self.line.push_at(arrival_ns + m.base_ns, (arrival_ns, m.base_ns, payload))
            return 1
        if type(payload) is not bytes:
            payload = bytes(payload)
        st = self.state
        n = decide_message(m.P, st, payload, arrival_ns)
        for c in range(n):
            self.line.push_at(int(st[LS.copy + 2 * c]), (arrival_ns, int(st[LS.copy + 1 + 2 * c]), payload))
        return n

    @property
    def lost(self) -> int:
        return int(self.state[LS.lost])

    @property
    def duplicated(self) -> int:
        return int(self.state[LS.duped])

    def ready(self, now_ns: int) -> bool:
        return self.line.ready(now_ns)

    def pop_ready(self, now_ns: int):
        return self.line.pop_ready(now_ns)

    def __len__(self) -> int:
        return len(self.line)


def as_model(d) -> LinkModel:
    """A LinkModel as given, or a constant delay [ns] as one."""
    return d if isinstance(d, LinkModel) else constant_model(int(d))


def channel_delay(delays: Delays, a: str, b: str) -> float:
    """The configured one-way delay [s] between two nodes (symmetric)."""
    return getattr(delays, channel(a, b).name)
