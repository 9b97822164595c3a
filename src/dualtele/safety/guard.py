"""One node's safety state: watchdog + engagement + event log + the stop decision.

Per tick the node calls `update(t_ns, links)`: the watchdog judges every peer, the node is
safe while any peer is stale or lost, and the engagement factor moves accordingly. Events
(a peer's status change, entering and leaving safe mode) are logged with their time. While
every peer is ok, the watchdog is consulted again only once a peer could have gone stale
(its newest arrival or release plus the gap: stamps only move forward), so a healthy tick
costs one comparison; `links` may be the mapping or a function returning it.

Policy (docs/faults.md): stale data is a network problem that may heal, so by default
(`on_stale: resume`) the node stays safe while it lasts and ramps back in once fresh data
flows; a lost peer (its liveliness token dropped: the process died or its session closed)
cannot rejoin (its clock, state and sequence numbers are gone), so the node holds safe for
`lost_hold` seconds, still recording, and then asks to stop with a message naming the peer.

A stop (`begin_stop`) makes the node safe for good and ramps it out: the law's weight fades
to 0 and `fade`, the node's factor on its whole command, falls linearly to 0 over the stop
ramp, so the devices end at rest with a zero command (docs/faults.md, "Stopping").
"""

from __future__ import annotations

import numpy as np

from dualtele.config import Safety
from dualtele.safety import state as Z
from dualtele.safety.ramp import Engagement
from dualtele.safety.watchdog import LOST, OK, STALE, PeerFlags


class _WatchView(PeerFlags):
    """The watchdog's part of the guard's state, as safety/watchdog.py's Watchdog shows it."""

    def __init__(self, guard: "SafetyGuard", peers, gap_s: float, first_s: float):
        self._g, self.peers = guard, tuple(peers)
        self.gap_ns = int(round(gap_s * 1e9))
        self.first_ns = int(round(first_s * 1e9))

    @property
    def gi(self) -> np.ndarray:
        return self._g.gi

    def mark_lost(self, peer: str) -> None:
        self._g.mark_lost(peer)


class SafetyGuard:
    """The node's safety state (arrays of safety/state.py) and its events, reasons and summary."""

    def __init__(self, s: Safety, node: str, peers, Ts: float):
        self.cfg = s
        self.hold_ns = int(round(s.lost_hold * 1e9))      # how long a lost (or stopping-stale) peer is held
        self.node = node
        self.peers = tuple(peers)
        self.watch = _WatchView(self, peers, s.stale_gap, s.first_message_timeout)
        eng = Engagement(s.ramp_in, s.ramp_out, Ts)
        self.gi, self.gf, self.ev = Z.new_state(len(self.peers), self.watch.gap_ns, self.watch.first_ns,
                                                self.hold_ns, s.on_stale == "stop", eng.up, eng.down)
        self._events: list[dict] = []
        self.stopping: str | None = None  # why the node stops (None: it does not)

    def arrays(self) -> tuple:
        return self.gi, self.gf, self.ev

    def begin_stop(self, why: str, ticks: int) -> None:
        """The node stops: from the next update on it is safe whatever its peers do, the law's
        weight g fades out no slower than `fade`, and `fade` (the node's factor on its whole
        command) falls linearly to 0 at the `ticks`-th update (at least one)."""
        if self.stopping is None:
            self.stopping = why
            self.gi[Z.GI.stopping] = 1
            self.gi[Z.GI.ramp_ticks] = max(1, int(ticks))
            self.gi[Z.GI.quiet] = -1

    @property
    def ramp_left(self) -> int:
        """Stop-ramp updates still to come (0 once the command is zero; 0 when not stopping)."""
        gi = self.gi
        return int(gi[Z.GI.ramp_ticks] - gi[Z.GI.ramp_done]) if self.stopping is not None else 0

    def mark_lost(self, peer: str) -> None:
        """The runtime saw the peer's liveliness token go (called from the node loop)."""
        if peer in self.peers:
            self.gi[Z.GI_PEERS + Z.GP_WIDTH * self.peers.index(peer) + Z.GP.lost] = 1
        self.gi[Z.GI.quiet] = -1

    def update(self, t_ns: int, links) -> float:
        """One tick from `links` (peer -> (last arrival, last release), None before the first;
        or a function returning it): the compiled update (the node step calls it directly)."""
        if callable(links):
            links = links()
        arr = np.array([Z.NONE if links.get(p, (None, None))[0] is None else links[p][0] for p in self.peers],
                       np.int64)
        rel = np.array([Z.NONE if links.get(p, (None, None))[1] is None else links[p][1] for p in self.peers],
                       np.int64)
        return Z.guard_update(self.gi, self.gf, self.ev, t_ns, arr, rel)

    @property
    def events(self) -> list[dict]:
        """Every event so far (a peer's status change, entering and leaving safe mode)."""
        self.drain()
        return self._events

    def drain(self) -> None:
        """Turn the events the compiled update queued into dicts."""
        n = int(self.gi[Z.GI.nev])
        E = Z.EV
        for t, kind, a, b, c, d in self.ev[:n][:, [E.t, E.kind, E.a, E.b, E.c, E.d]].tolist():
            if kind == Z.EV_PEER:
                self._events.append({"t_s": t * 1e-9, "peer": self.peers[a], "from": Z.STATUS[b], "to": Z.STATUS[c]})
            else:
                st = [b, c][:len(self.peers)]
                bad = [f"{p} {Z.STATUS[s]}" for p, s in zip(self.peers, st) if s != Z.OK_]
                self._events.append({"t_s": t * 1e-9, "safe": bool(a), "why": ", ".join(bad) or
                                     (f"stopping: {self.stopping}" if d else "all peers ok")})
        self.gi[Z.GI.nev] = 0

    @property
    def safe(self) -> bool:
        return bool(self.gi[Z.GI.safe])

    @property
    def g(self) -> float:
        return float(self.gf[Z.GF.g])

    @property
    def fade(self) -> float:
        return float(self.gf[Z.GF.fade])

    @property
    def episodes(self) -> int:
        return int(self.gi[Z.GI.episodes])

    @property
    def safe_ticks(self) -> int:
        return int(self.gi[Z.GI.safe_ticks])

    @property
    def limited(self) -> int:
        """Ticks whose command hit the force / torque limit."""
        return int(self.gi[Z.GI.limited])

    @property
    def first_lost(self) -> tuple[str, int] | None:
        q = int(self.gi[Z.GI.fl_peer])
        return (self.peers[q], int(self.gi[Z.GI.fl_t])) if q >= 0 else None

    @property
    def first_stale(self) -> tuple[str, int] | None:
        q = int(self.gi[Z.GI.fs_peer])
        return (self.peers[q], int(self.gi[Z.GI.fs_t])) if q >= 0 else None

    def stop_reason(self, t_ns: int) -> str | None:
        """Why the run should stop now (None: keep going, or already stopping)."""
        return self.stop_message(int(Z.stop_code(self.gi, t_ns)))

    def stop_message(self, code: int) -> str | None:
        """The words of a stop code of safety/state.py `stop_code`."""
        if code == Z.STOP_NONE:
            return None
        status = self.watch.status
        if code == Z.STOP_LOST:
            first = (self.first_lost or ("",))[0]
            peers = sorted((p for p in self.peers if status[p] == LOST), key=lambda p: p != first)   # the first lost first
            silent = [p for p in peers if p in self.watch.silent]
            at = f"at t = {int(self.gi[Z.GI.lost_since]) * 1e-9:.3f} s"
            why = f"liveliness token dropped {at}"
            if silent:
                why = "; ".join(([] if len(silent) == len(peers) else ["liveliness token dropped"]) + [
                    f"nothing received from {', '.join(silent)} within safety.first_message_timeout = "
                    f"{self.cfg.first_message_timeout:g} s of t = 0 (a channel that never delivers, or a longer "
                    f"delay)", f"lost {at}"])
            return f"lost peer {', '.join(peers)} ({why}); held safe, stopped"
        peers = [p for p in self.peers if status[p] == STALE]
        return (f"lost peer {', '.join(peers)} (no data for {self.cfg.stale_gap:g} s at t = "
                f"{int(self.gi[Z.GI.stale_since]) * 1e-9:.3f} s; safety.on_stale = stop)")

    def summary(self) -> dict:
        fl = self.first_lost
        return {"episodes": self.episodes, "safe_ticks": self.safe_ticks, "limited_ticks": self.limited,
                "status": dict(self.watch.status), "events": list(self.events),
                "never_heard": sorted(self.watch.silent),
                "first_lost": ({"peer": fl[0], "t_s": fl[1] * 1e-9} if fl else None)}


def describe(ev: dict) -> str:
    """One event of `SafetyGuard.events` as a log line."""
    return f"t = {ev['t_s']:.3f} s: " + (
        f"peer {ev['peer']} {ev['from']} -> {ev['to']}" if "peer" in ev else
        ("SAFE MODE (" + ev["why"] + ")" if ev["safe"] else "leaving safe mode, ramping in"))


__all__ = ["SafetyGuard", "describe", "OK", "STALE", "LOST"]
