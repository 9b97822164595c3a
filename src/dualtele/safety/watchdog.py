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

The judgement is the compiled one of safety/state.py (`watch`, `quiet_until`), which the
node step runs; this class is its face for callers with a mapping of link stamps.
"""

from __future__ import annotations

import numpy as np

from dualtele.safety import state as Z

OK, STALE, LOST = Z.STATUS


class PeerFlags:
    """The peers' status as the compiled state `gi` holds it (safety/state.py): per peer its
    status and its lost and silent flags. Subclasses give `peers` and `gi`."""
    peers: tuple
    gi: np.ndarray

    def _flag(self, k: int) -> set[str]:
        gi = self.gi
        return {p for q, p in enumerate(self.peers) if gi[Z.GI_PEERS + Z.GP_WIDTH * q + k]}

    @property
    def status(self) -> dict[str, str]:
        gi = self.gi
        return {p: Z.STATUS[gi[Z.GI_PEERS + Z.GP_WIDTH * q + Z.GP.status]] for q, p in enumerate(self.peers)}

    @property
    def lost(self) -> set[str]:
        return self._flag(Z.GP.lost)

    @property
    def silent(self) -> set[str]:
        """Lost because nothing was ever heard from them."""
        return self._flag(Z.GP.silent)

    def bad(self) -> list[str]:
        st = self.status
        return [p for p in self.peers if st[p] != OK]


class Watchdog(PeerFlags):
    def __init__(self, peers, gap_s: float, first_s: float, start_ns: int = 0):
        self.peers = tuple(peers)
        self.gap_ns = int(round(gap_s * 1e9))
        self.first_ns = int(round(first_s * 1e9))
        self.start_ns = int(start_ns)
        self.gi, _, self.ev = Z.new_state(len(self.peers), self.gap_ns, self.first_ns, 0, False, 0.0, 0.0, start_ns)

    def mark_lost(self, peer: str) -> None:
        if peer in self.peers:
            self.gi[Z.GI_PEERS + Z.GP_WIDTH * self.peers.index(peer) + Z.GP.lost] = 1

    def _stamps(self, links: dict) -> tuple[np.ndarray, np.ndarray]:
        get = [links.get(p, (None, None)) for p in self.peers]
        return (np.array([Z.NONE if a is None else a for a, _ in get], np.int64),
                np.array([Z.NONE if r is None else r for _, r in get], np.int64))

    def update(self, t_ns: int, links: dict[str, tuple[int | None, int | None]]) -> dict[str, tuple[str, str]]:
        """New status of every peer at time t_ns; returns the changes {peer: (old, new)}."""
        self.gi[Z.GI.nev] = 0
        Z.watch(self.gi, self.ev, t_ns, *self._stamps(links))
        E = Z.EV
        rows = self.ev[:self.gi[Z.GI.nev]][:, [E.a, E.b, E.c]].tolist()
        return {self.peers[q]: (Z.STATUS[b], Z.STATUS[c]) for q, b, c in rows}

    def quiet_until(self, links: dict) -> int:
        """The last time [ns] at which, with these stamps, every peer not lost is still ok
        (newer stamps only move it later)."""
        return int(Z.quiet_until(self.gi, *self._stamps(links)))
