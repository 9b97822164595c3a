"""Per-peer link health from arrival gaps (never message age: the delay is unknown).

A peer is
- "lost" once its liveliness token is gone, or when nothing from it has been released and
  accepted `first_s` after the start (a channel that never delivers: sticky, like a peer that
  died, which does not rejoin a run),
- "stale" when nothing new has arrived from it for longer than `gap` (the transport's
  arrival stamps), or when nothing new has been released by the delay shim and accepted
  for longer than `gap` after the first release (garbage keeps arriving, or the stream
  that reaches the controller has a hole),
- "ok" otherwise.
Before the first arrival the start of the run counts as the last arrival, so a peer that
never sends goes stale `gap` after t = 0. Before the first release nothing is stale by its
release gap (the first message needs the channel's delay, which the node does not know), but
a peer not heard from `first_s` after t = 0 is lost (`silent` names such peers).
"""

from __future__ import annotations

OK, STALE, LOST = "ok", "stale", "lost"


class Watchdog:
    def __init__(self, peers, gap_s: float, first_s: float, start_ns: int = 0):
        self.peers = tuple(peers)
        self.gap_ns = int(round(gap_s * 1e9))
        self.first_ns = int(round(first_s * 1e9))
        self.start_ns = int(start_ns)
        self.status = {p: OK for p in self.peers}
        self.lost: set[str] = set()
        self.silent: set[str] = set()        # lost because nothing was ever heard from them

    def mark_lost(self, peer: str) -> None:
        if peer in self.status:
            self.lost.add(peer)

    def update(self, t_ns: int, links: dict[str, tuple[int | None, int | None]]) -> dict[str, tuple[str, str]]:
        """New status of every peer at time t_ns; returns the changes {peer: (old, new)}."""
        changes = {}
        for p in self.peers:
            arrival, release = links.get(p, (None, None))
            if release is None and p not in self.lost and t_ns - self.start_ns > self.first_ns:
                self.lost.add(p)
                self.silent.add(p)
            if p in self.lost:
                new = LOST
            else:
                gap_in = t_ns - (arrival if arrival is not None else self.start_ns)
                gap_out = t_ns - release if release is not None else 0
                new = STALE if (gap_in > self.gap_ns or gap_out > self.gap_ns) else OK
            if new != self.status[p]:
                changes[p] = (self.status[p], new)
                self.status[p] = new
        return changes

    def quiet_until(self, links: dict) -> int:
        """The last time [ns] at which, with these stamps, every peer not lost is still ok
        (newer stamps only move it later)."""
        until = None
        for p in self.peers:
            arrival, release = links.get(p, (None, None))
            u = (arrival if arrival is not None else self.start_ns) + self.gap_ns
            u = min(u, release + self.gap_ns if release is not None else self.start_ns + self.first_ns)
            until = u if until is None else min(until, u)
        return until if until is not None else -1

    def bad(self) -> list[str]:
        return [p for p in self.peers if self.status[p] != OK]
