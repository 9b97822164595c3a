"""Which peers a node process calls lost, from its bus's liveliness and control facts, and how
its own stalls bear on that.

A peer is lost when its liveliness token is gone and it neither announced a clean finish
(`ctl/done`) nor asked to stop (`ctl/stop`). Normally the token's going is judged at once.
After a stall (runtime/pacing.py `resync`: the host did not run this process) the bus's
threads were frozen too: what the peers said meanwhile — a finish, a stop request — and the
liveliness changes are delivered in a burst once the process runs again, in no set order. So
for `grace_s` after a stall a gone token is not judged yet: a finish or stop still in that
burst is taken for what it was. A token still gone after the grace, with no word from the
peer, is a loss, and one that most likely the node's own stall caused (its peers judged *it*
lost: their Zenoh link lease ran out, or their run ended without its finish reaching us):
`after_stall` names those peers, and the node's exit message says so.
"""

from __future__ import annotations

GRACE_S = 0.1      # after a stall: the bus's backlog is delivered within milliseconds of the process running again


class Presence:
    def __init__(self, peers, grace_s: float = GRACE_S):
        self.peers = tuple(peers)
        self.grace_ns = int(round(grace_s * 1e9))
        self.lost: set[str] = set()
        self.after_stall: set[str] = set()      # first seen gone right after a stall of ours
        self.stall: tuple[int, int] | None = None   # the last stall: (its start, its end) [ns, node clock]

    def stalled(self, from_ns: int, to_ns: int) -> None:
        """The loop did not run from `from_ns` (the skipped tick's deadline) to `to_ns`."""
        self.stall = (from_ns, to_ns)

    def newly_lost(self, now_ns: int, alive, done, stopping=()) -> list[str]:
        """Peers to call lost now: token gone, no finish, no stop request, outside the grace."""
        out = []
        in_grace = self.stall is not None and now_ns - self.stall[1] < self.grace_ns
        for p in self.peers:
            if p in alive or p in self.lost or p in done or p in stopping:
                continue
            if in_grace:
                self.after_stall.add(p)          # judged once the grace is over, if no word came
                continue
            self.lost.add(p)
            out.append(p)
        return out

    def note(self) -> str:
        """What the exit message adds when a loss followed a stall of this node ("" if none)."""
        peers = self.after_stall & self.lost
        if not peers or self.stall is None:
            return ""
        a, b = self.stall
        return (f"; {', '.join(sorted(peers))} left while this node was stalled ({(b - a) * 1e-9:.3f} s "
                f"from t = {a * 1e-9:.3f} s): no finish or stop of theirs reached it, so they most likely judged "
                f"it lost")
