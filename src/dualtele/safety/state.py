"""A node's safety state as arrays and its compiled per-tick update: the watchdog's judgement
of every peer (safety/watchdog.py), safe mode, the engagement factor (safety/ramp.py) and the
stop ramp (safety/guard.py), with the events of the tick queued for the shell.

gi (int64, GUARD_INTS, then PEER_INTS per peer): safe, stopping, the stop ramp's ticks and
those done, the quiet horizon, since when a peer is lost or stale (NONE: not), counters, the
first loss and staleness, the queued events, the watchdog's parameters, then per peer its
status, lost and silent flags.
gf (float64, GUARD_FLOATS): the engagement g, the stop ramp's fade, the ramp steps per tick.
ev (int64, rows of EVENT_ROW): t, kind (peer change / safe change), the peer or the new safe
flag, old and new status (peer change) or the peers' statuses and the stop flag (safe change).
"""

from __future__ import annotations

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel
from dualtele.units import NONE

OK_, STALE_, LOST_ = 0, 1, 2
STATUS = ("ok", "stale", "lost")
GUARD_INTS = Block("guard ints", (             # gi (int64): its fixed fields, then PEER_INTS per peer
    Field("safe", 1, "-", "1: safe mode"),
    Field("stopping", 1, "-", "1: the stop ramp runs"),
    Field("ramp_ticks", 1, "ticks", "the stop ramp's length"),
    Field("ramp_done", 1, "ticks", "the stop ramp's ticks done"),
    Field("quiet", 1, "ns", "until when every peer is surely ok (-1: look every tick)"),
    Field("lost_since", 1, "ns", "since when a peer is lost (NONE: none is)"),
    Field("stale_since", 1, "ns", "since when a peer is stale (NONE: none is)"),
    Field("episodes", 1, "-", "safe-mode episodes (a stop ramp is none)"),
    Field("safe_ticks", 1, "ticks", "ticks in safe mode"),
    Field("limited", 1, "ticks", "ticks whose command was limited"),
    Field("fl_peer", 1, "-", "the first peer lost (-1: none)"),
    Field("fl_t", 1, "ns", "when it was lost"),
    Field("fs_peer", 1, "-", "the first peer stale (-1: none)"),
    Field("fs_t", 1, "ns", "when it went stale"),
    Field("nev", 1, "-", "events queued (rows of ev)"),
    Field("gap", 1, "ns", "the watchdog's gap: longer without news is stale"),
    Field("first", 1, "ns", "the wait for a peer's first message: longer is lost"),
    Field("start", 1, "ns", "the run's start"),
    Field("hold", 1, "ns", "lost (or stale, stop_stale) this long: ask to stop"),
    Field("stop_stale", 1, "-", "1: safety.on_stale = stop"),
    Field("nq", 1, "-", "the peers"),
))
PEER_INTS = Block("guard peer ints", (           # per peer q, from GI_PEERS + GP_WIDTH q
    Field("status", 1, "-", "OK_, STALE_ or LOST_"),
    Field("lost", 1, "-", "1: lost (liveliness, or no first message in time)"),
    Field("silent", 1, "-", "1: never heard from"),
))
EVENT_ROW = Block("guard event", (               # a row of ev (int64)
    Field("t", 1, "ns", "when"),
    Field("kind", 1, "-", "EV_PEER or EV_SAFE"),
    Field("a", 1, "-", "the peer, or the new safe flag"),
    Field("b", 1, "-", "the old status, or peer 0's status"),
    Field("c", 1, "-", "the new status, or peer 1's status"),
    Field("d", 1, "-", "0, or the stop flag"),
))
GUARD_FLOATS = Block("guard floats", (           # gf (float64)
    Field("g", 1, "-", "the engagement factor"),
    Field("fade", 1, "-", "the stop ramp's fade of the command"),
    Field("up", 1, "1/tick", "g's rise per tick"),
    Field("down", 1, "1/tick", "g's fall per tick"),
))
GI, GP, EV, GF = GUARD_INTS.at, PEER_INTS.at, EVENT_ROW.at, GUARD_FLOATS.at
GI_PEERS, GP_WIDTH = GUARD_INTS.size, PEER_INTS.size    # peer q's record: gi[GI_PEERS + GP_WIDTH q + GP.*]
EV_PEER, EV_SAFE = 0, 1
N_EV = 64                           # events a tick can queue at most: a few; drained every tick or chunk
STOP_NONE, STOP_LOST, STOP_STALE = 0, 1, 2


def new_state(n_peers: int, gap_ns: int, first_ns: int, hold_ns: int, stop_stale: bool, up: float, down: float,
              start_ns: int = 0):
    gi = np.zeros(GI_PEERS + GP_WIDTH * n_peers, np.int64)
    gi[[GI.lost_since, GI.stale_since]] = NONE
    gi[[GI.fl_peer, GI.fs_peer, GI.quiet]] = -1
    gi[GI.gap], gi[GI.first], gi[GI.start], gi[GI.hold] = gap_ns, first_ns, start_ns, hold_ns
    gi[GI.stop_stale], gi[GI.nq] = stop_stale, n_peers
    gf = GUARD_FLOATS.pack(g=0.0, fade=1.0, up=up, down=down)
    return gi, gf, EVENT_ROW.zeros(N_EV, dtype=np.int64)


@kernel
def _event(gi, ev, t, kind, a, b, c, d):
    n = gi[GI.nev]
    if n < ev.shape[0]:
        ev[n, EV.t], ev[n, EV.kind], ev[n, EV.a], ev[n, EV.b], ev[n, EV.c], ev[n, EV.d] = t, kind, a, b, c, d
        gi[GI.nev] = n + 1


@kernel
def watch(gi, ev, t_ns, arr, rel):
    """The watchdog: every peer's status at t_ns from its newest arrival and release."""
    for q in range(gi[GI.nq]):
        o = GI_PEERS + GP_WIDTH * q
        if rel[q] == NONE and gi[o + GP.lost] == 0 and t_ns - gi[GI.start] > gi[GI.first]:
            gi[o + GP.lost] = 1
            gi[o + GP.silent] = 1
        if gi[o + GP.lost] > 0:
            new = LOST_
        else:
            gap_in = t_ns - (arr[q] if arr[q] != NONE else gi[GI.start])
            gap_out = t_ns - rel[q] if rel[q] != NONE else 0
            new = STALE_ if (gap_in > gi[GI.gap] or gap_out > gi[GI.gap]) else OK_
        if new != gi[o + GP.status]:
            _event(gi, ev, t_ns, EV_PEER, q, gi[o + GP.status], new, 0)
            gi[o + GP.status] = new
            if new == LOST_ and gi[GI.fl_peer] < 0:
                gi[GI.fl_peer], gi[GI.fl_t] = q, t_ns
            if new == STALE_ and gi[GI.fs_peer] < 0:
                gi[GI.fs_peer], gi[GI.fs_t] = q, t_ns


@kernel
def quiet_until(gi, arr, rel):
    """The last time at which, with these stamps, every peer is still ok."""
    until = -1
    for q in range(gi[GI.nq]):
        u = (arr[q] if arr[q] != NONE else gi[GI.start]) + gi[GI.gap]
        u = min(u, rel[q] + gi[GI.gap] if rel[q] != NONE else gi[GI.start] + gi[GI.first])
        until = u if q == 0 else min(until, u)
    return until


@kernel
def engage(gf, safe):
    if safe:
        gf[GF.g] = max(0.0, gf[GF.g] - gf[GF.down])
    else:
        gf[GF.g] = min(1.0, gf[GF.g] + gf[GF.up])
    return gf[GF.g]


@kernel
def guard_update(gi, gf, ev, t_ns, arr, rel):
    """One tick of the guard (safety/guard.py `SafetyGuard.update`): returns g."""
    if t_ns <= gi[GI.quiet] and gi[GI.safe] == 0:
        return engage(gf, False)
    watch(gi, ev, t_ns, arr, rel)
    lost, stale = False, False
    for q in range(gi[GI.nq]):
        s = gi[GI_PEERS + GP_WIDTH * q + GP.status]
        lost = lost or s == LOST_
        stale = stale or s == STALE_
    safe = lost or stale or gi[GI.stopping] > 0
    if safe != (gi[GI.safe] > 0):
        s1 = gi[GI_PEERS + GP_WIDTH + GP.status] if gi[GI.nq] > 1 else 0
        _event(gi, ev, t_ns, EV_SAFE, 1 if safe else 0, gi[GI_PEERS + GP.status], s1, gi[GI.stopping])
        gi[GI.safe] = 1 if safe else 0
        if safe and gi[GI.stopping] == 0:          # a stop ramp is no episode
            gi[GI.episodes] += 1
    if safe:
        gi[GI.safe_ticks] += 1
    if lost:
        if gi[GI.lost_since] == NONE:
            gi[GI.lost_since] = t_ns
    else:
        gi[GI.lost_since] = NONE
    if stale:
        if gi[GI.stale_since] == NONE:
            gi[GI.stale_since] = t_ns
    else:
        gi[GI.stale_since] = NONE
    if not safe:
        gi[GI.quiet] = quiet_until(gi, arr, rel)
    g = engage(gf, safe)
    if gi[GI.stopping] > 0:
        gi[GI.ramp_done] = min(gi[GI.ramp_done] + 1, gi[GI.ramp_ticks])
        gf[GF.fade] = 1.0 - gi[GI.ramp_done] / gi[GI.ramp_ticks]
        g = min(g, gf[GF.fade])
        gf[GF.g] = g
    return g


@kernel
def stop_code(gi, t_ns):
    """Whether the node asks the run to stop now (STOP_*): a peer lost for the hold time, or
    (safety.on_stale = stop) stale for it; never while already stopping."""
    if gi[GI.stopping] > 0:
        return STOP_NONE
    if gi[GI.lost_since] != NONE and t_ns - gi[GI.lost_since] >= gi[GI.hold]:
        return STOP_LOST
    if gi[GI.stop_stale] > 0 and gi[GI.stale_since] != NONE and t_ns - gi[GI.stale_since] >= gi[GI.hold]:
        return STOP_STALE
    return STOP_NONE
