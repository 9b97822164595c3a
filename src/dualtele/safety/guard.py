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

from dualtele.config import Safety
from dualtele.safety.ramp import Engagement
from dualtele.safety.watchdog import LOST, OK, STALE, Watchdog


class SafetyGuard:
    def __init__(self, s: Safety, node: str, peers, Ts: float):
        self.cfg = s
        self.hold_ns = int(round(s.lost_hold * 1e9))      # how long a lost (or stopping-stale) peer is held
        self.node = node
        self.watch = Watchdog(peers, s.stale_gap, s.first_message_timeout)
        self.engage = Engagement(s.ramp_in, s.ramp_out, Ts)
        self.safe = False
        self.events: list[dict] = []
        self.episodes = 0
        self.safe_ticks = 0
        self.limited = 0                 # ticks whose command hit the force / torque limit
        self._lost_since: int | None = None
        self._stale_since: int | None = None
        self.first_lost: tuple[str, int] | None = None     # (peer, t_ns) of the first loss
        self.first_stale: tuple[str, int] | None = None
        self._quiet_until = -1            # every peer is ok at least until then [ns]
        self.fade = 1.0                   # the stop ramp's factor on the whole command (1: no stop)
        self.stopping: str | None = None  # why the node stops (None: it does not)
        self._ramp_ticks = 0
        self._ramp_done = 0

    def begin_stop(self, why: str, ticks: int) -> None:
        """The node stops: from the next update on it is safe whatever its peers do, the law's
        weight g fades out no slower than `fade`, and `fade` (the node's factor on its whole
        command) falls linearly to 0 at the `ticks`-th update (at least one)."""
        if self.stopping is None:
            self.stopping = why
            self._ramp_ticks = max(1, int(ticks))
            self._quiet_until = -1

    @property
    def ramp_left(self) -> int:
        """Stop-ramp updates still to come (0 once the command is zero; 0 when not stopping)."""
        return self._ramp_ticks - self._ramp_done if self.stopping is not None else 0

    def mark_lost(self, peer: str) -> None:
        """The runtime saw the peer's liveliness token go (called from the node loop)."""
        self.watch.mark_lost(peer)
        self._quiet_until = -1

    def update(self, t_ns: int, links) -> float:
        if t_ns <= self._quiet_until and not self.safe:
            return self.engage.step(False)
        if callable(links):
            links = links()
        for p, (old, new) in self.watch.update(t_ns, links).items():
            self.events.append({"t_s": t_ns * 1e-9, "peer": p, "from": old, "to": new})
            if new == LOST and self.first_lost is None:
                self.first_lost = (p, t_ns)
            if new == STALE and self.first_stale is None:
                self.first_stale = (p, t_ns)
        bad = self.watch.bad()
        safe = bool(bad) or self.stopping is not None
        if safe != self.safe:
            self.events.append({"t_s": t_ns * 1e-9, "safe": safe,
                                "why": ", ".join(f"{p} {self.watch.status[p]}" for p in bad) or
                                (f"stopping: {self.stopping}" if self.stopping else "all peers ok")})
            self.safe = safe
            if safe and self.stopping is None:      # a stop ramp is no episode
                self.episodes += 1
        if safe:
            self.safe_ticks += 1
        lost = any(self.watch.status[p] == LOST for p in bad)
        stale = any(self.watch.status[p] == STALE for p in bad)
        self._lost_since = (self._lost_since if self._lost_since is not None else t_ns) if lost else None
        self._stale_since = (self._stale_since if self._stale_since is not None else t_ns) if stale else None
        if not safe:
            self._quiet_until = self.watch.quiet_until(links)
        g = self.engage.step(safe)
        if self.stopping is not None:
            self._ramp_done = min(self._ramp_done + 1, self._ramp_ticks)
            self.fade = 1.0 - self._ramp_done / self._ramp_ticks
            g = self.engage.g = min(g, self.fade)
        return g

    @property
    def g(self) -> float:
        return self.engage.g

    def stop_reason(self, t_ns: int) -> str | None:
        """Why the run should stop now (None: keep going, or already stopping)."""
        if self.stopping is not None:
            return None
        if self._lost_since is not None and t_ns - self._lost_since >= self.hold_ns:
            peers = sorted((p for p in self.watch.peers if self.watch.status[p] == LOST),
                           key=lambda p: p != (self.first_lost or ("",))[0])     # the first lost first
            silent = [p for p in peers if p in self.watch.silent]
            at = f"at t = {self._lost_since * 1e-9:.3f} s"
            why = f"liveliness token dropped {at}"
            if silent:
                why = "; ".join(([] if len(silent) == len(peers) else ["liveliness token dropped"]) + [
                    f"nothing received from {', '.join(silent)} within safety.first_message_timeout = "
                    f"{self.cfg.first_message_timeout:g} s of t = 0 (a channel that never delivers, or a longer "
                    f"delay)", f"lost {at}"])
            return f"lost peer {', '.join(peers)} ({why}); held safe, stopped"
        if (self.cfg.on_stale == "stop" and self._stale_since is not None
                and t_ns - self._stale_since >= self.hold_ns):
            peers = [p for p in self.watch.peers if self.watch.status[p] == STALE]
            return (f"lost peer {', '.join(peers)} (no data for {self.cfg.stale_gap:g} s at t = "
                    f"{self._stale_since * 1e-9:.3f} s; safety.on_stale = stop)")
        return None

    def summary(self) -> dict:
        return {"episodes": self.episodes, "safe_ticks": self.safe_ticks, "limited_ticks": self.limited,
                "status": dict(self.watch.status), "events": list(self.events),
                "never_heard": sorted(self.watch.silent),
                "first_lost": ({"peer": self.first_lost[0], "t_s": self.first_lost[1] * 1e-9}
                               if self.first_lost else None)}


def describe(ev: dict) -> str:
    """One event of `SafetyGuard.events` as a log line."""
    return f"t = {ev['t_s']:.3f} s: " + (
        f"peer {ev['peer']} {ev['from']} -> {ev['to']}" if "peer" in ev else
        ("SAFE MODE (" + ev["why"] + ")" if ev["safe"] else "leaving safe mode, ramping in"))


__all__ = ["SafetyGuard", "describe", "OK", "STALE", "LOST"]
