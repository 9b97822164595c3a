"""One node's whole per-tick transition as one compiled call over its arrays (`node_step`):

1. release and admit the messages already arrived (transport/channel.py `poll`);
2. the watchdog, engagement and the stop ramp (safety/state.py `guard_update`);
3. the law (`law_tick`: the scheme's master or slave tick, by the node's role), with the slave's
   hold cue (went safe now, or the first tick);
4. the stop ramp's fade of the command, the count of limited commands;
5. the publish block: the encoded message (messages/codec.py's layout) into `pub`;
6. whether the row is recorded (every `decimate`-th tick, and the stop ramp's last) and, if
   it is, the divergence check (safety/divergence.py `row_beyond`).

What is not compiled stays with the caller (runtime/loop.py `NodeLoop`, the I/O shell): the
device's reading before (and the Python-only part of a tick: Pinocchio, filterpy), the
command to the device, the bus, the recorder, the observers, the device's advance.
`NodeArrays` gathers a node's arrays from its objects, in the tuples `node_step` takes, and
in an address table (runtime/table.py) for `node_step_at`, the same step called from Python
with six arguments instead of some thirty arrays, each of which costs an unboxing per call;
`node_views` rebuilds the arrays from that table inside compiled code (the shell's step and
the lock-step loop's spans), as views that own no memory and so cost no reference counts.

The step is one source for every scheme, transformed per scheme: `MASTER_TICK` and
`SLAVE_TICK` are bound to the scheme's two law kernels by `jit.specialize` (`for_scheme`), so a
run compiles its own scheme's laws and no other, and each scheme's step caches on its own.
Unbound, the step does not compile: a scheme without a law is refused when it is declared
(schemes/registry.py), never run as zeros.
"""

from __future__ import annotations

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel, specialize
from dualtele.messages.codec import HEADER, MAGIC, SENDER_IDS, VERSION, kind_of
from dualtele.runtime.table import AddressTable, view1, view2, view3
from dualtele.schemes import registry
from dualtele.safety.divergence import row_beyond
from dualtele.safety.state import GF, GI, guard_update
from dualtele.transport.channel import CI, links, poll

NODE_INTS = Block("node ints", (                 # ni: a node's step counters and layout (int64)
    Field("k", 1, "ticks", "the ticks stepped"),
    Field("seq", 1, "-", "the sequence number of the last message published"),
    Field("role", 1, "-", "the node's role: MASTER_ROLE or SLAVE_ROLE (which of the scheme's laws it runs)"),
    Field("dec", 1, "ticks", "output.decimate: every dec-th tick is recorded"),
    Field("sat", 1, "-", "the row's column of the saturation flag"),
    Field("sent0", 1, "-", "the row's first column of the sent block"),
    Field("nsent", 1, "-", "the sent block's width"),
    Field("cmd0", 1, "-", "the row's first column of the device command"),
    Field("ncmd", 1, "-", "the command's width"),
    Field("rej", 1, "-", "rejected messages the poll holds for the shell to name (0: no drain needed)"),
))
NI = NODE_INTS.at
MASTER_ROLE, SLAVE_ROLE = 0, 1
NOT_RECORDED = -3
POLL_AGAIN = -4          # the ring of rejected messages is full: name them, then step again (same t_ns)
MASTER_TICK = SLAVE_TICK = None           # the scheme's law kernels, bound by `for_scheme`


@kernel(inline=True)
def law_tick(role, p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    """The scheme's law of the node's role on its blocks (a master's law takes no hold cue)."""
    if role == SLAVE_ROLE:
        SLAVE_TICK(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now)
    else:
        MASTER_TICK(p, s, coef, tm, ix, obs, tr, row, t, g, safe)


@kernel
def node_step(t_ns, ni, row, law, dev, ch, grd, pub, chk, lk):
    """One tick at t_ns (see the module's docstring): NOT_RECORDED, or the recorded row's
    divergence verdict (-1: within the limits)."""
    p, s, coef, tm, ix = law
    obs, tr = dev
    ci, lq, lb, adm, H, A, G, prefix, lim, rule, drops, first, rj, rjl, _, _ = ch
    gi, gf, ev = grd
    cidx, clim = chk
    arr, rel = lk
    if not poll(ci, lq, lb, adm, H, A, G, prefix, lim, rule, drops, first, rj, rjl, row, t_ns):
        return POLL_AGAIN
    links(ci, adm, arr, rel)
    held = 0
    for q in range(ci.shape[0]):
        held += ci[q, CI.rej] + ci[q, CI.rej_lost]
    ni[NI.rej] = held
    was = gi[GI.safe] > 0
    g = guard_update(gi, gf, ev, t_ns, arr, rel)
    safe = gi[GI.safe] > 0
    law_tick(ni[NI.role], p, s, coef, tm, ix, obs, tr, row, t_ns * 1e-9, g, safe, (safe and not was) or ni[NI.k] == 0)
    c0, nc = ni[NI.cmd0], ni[NI.ncmd]
    fade = gf[GF.fade]
    if fade < 1.0:
        for i in range(c0, c0 + nc):
            row[i] *= fade
    if row[ni[NI.sat]] > 0.0:
        gi[GI.limited] += 1
    ni[NI.seq] += 1
    pub[8:16].view(np.uint64)[0] = np.uint64(ni[NI.seq])
    pub[16:24].view(np.int64)[0] = t_ns
    s0 = ni[NI.sent0]
    v = pub[24:].view(np.float64)
    for i in range(ni[NI.nsent]):
        v[i] = row[s0 + i]
    k = ni[NI.k]
    ni[NI.k] = k + 1
    last = gi[GI.stopping] > 0 and gi[GI.ramp_ticks] - gi[GI.ramp_done] == 0
    if k % ni[NI.dec] == 0 or last:
        return row_beyond(row, cidx, clim)
    return NOT_RECORDED


i8, f8, u1 = np.int64, np.float64, np.uint8
# node_step's arrays but the device's readings and the growing delay line (lq, lb), in
# its order: node_step_at's views read them row by row in this order
NODE_TABLE = (("ni", i8, 1), ("row", f8, 1),
              ("P", f8, 1), ("S", f8, 1), ("coef", f8, 1), ("T", f8, 1), ("ix", i8, 1),
              ("ci", i8, 2), ("adm", i8, 2), ("H", i8, 3), ("A", i8, 3), ("G", i8, 2), ("prefix", u1, 2),
              ("lim", f8, 2), ("rule", i8, 1), ("drops", i8, 2), ("first", i8, 2), ("rj", u1, 3), ("rjl", i8, 3),
              ("netP", f8, 2), ("netS", i8, 2),
              ("gi", i8, 1), ("gf", f8, 1), ("ev", i8, 2), ("pub", u1, 1), ("cidx", i8, 1), ("clim", f8, 1),
              ("arr", i8, 1), ("rel", i8, 1))


@kernel(inline=True)
def node_views(tab, lq, lb):
    """A node's arrays for `node_step`, but the device's readings: (ni, row, law, channels,
    guard, pub, check, links), rebuilt from NODE_TABLE's address table `tab` and the delay
    line `lq`, `lb`. The views own no memory, so passing and unpacking them costs no atomic
    reference count (a tuple of the arrays themselves costs two per array at every unpacking)."""
    law = (view1(tab, 2, f8), view1(tab, 3, f8), view1(tab, 4, f8), view1(tab, 5, f8), view1(tab, 6, i8))
    ch = (view2(tab, 7, i8), lq, lb, view2(tab, 8, i8), view3(tab, 9, i8), view3(tab, 10, i8), view2(tab, 11, i8),
          view2(tab, 12, u1), view2(tab, 13, f8), view1(tab, 14, i8), view2(tab, 15, i8), view2(tab, 16, i8),
          view3(tab, 17, u1), view3(tab, 18, i8), view2(tab, 19, f8), view2(tab, 20, i8))
    grd = (view1(tab, 21, i8), view1(tab, 22, f8), view2(tab, 23, i8))
    return (view1(tab, 0, i8), view1(tab, 1, f8), law, ch, grd, view1(tab, 24, u1),
            (view1(tab, 25, i8), view1(tab, 26, f8)), (view1(tab, 27, i8), view1(tab, 28, i8)))


@kernel
def node_step_at(t_ns, obs, tr, lq, lb, tab):
    """`node_step` over NODE_TABLE's address table `tab`, the delay line `lq`, `lb` and the
    device's readings."""
    ni, row, law, ch, grd, pub, chk, lk = node_views(tab, lq, lb)
    return node_step(t_ns, ni, row, law, (obs, tr), ch, grd, pub, chk, lk)


def law_bindings(scheme: str) -> dict:
    """The globals `for_scheme` binds: the scheme's master and slave tick kernels."""
    s = registry.get(scheme)
    return {"MASTER_TICK": s.master.tick, "SLAVE_TICK": s.slave.tick}


def for_scheme(kern, scheme: str):
    """`kern` (node_step_at, the lock-step loop's run_ticks, ...) with the scheme's laws bound."""
    return specialize(kern, **law_bindings(scheme))


class NodeArrays:
    """A node's arrays for `node_step`, shared with its objects (the node's P, S, T, the
    device's readings, the inbox's and the guard's arrays): `step(t_ns, obs, tr)` is the call."""

    def __init__(self, cfg, core, row, inbox, check):
        lay = core.layout
        cmd = core.cmd
        self.ni = NODE_INTS.zeros(dtype=np.int64)
        self.ni[NI.role] = SLAVE_ROLE if core.law.role == "slave" else MASTER_ROLE
        self.ni[NI.dec], self.ni[NI.sat] = cfg.output.decimate, lay["saturated"]
        self.scheme = cfg.scheme
        self.step_at = for_scheme(node_step_at, cfg.scheme)
        self.ni[NI.sent0], self.ni[NI.nsent] = lay.sent.start, lay.sent.stop - lay.sent.start
        self.ni[NI.cmd0], self.ni[NI.ncmd] = cmd.start, cmd.stop - cmd.start
        self.row = row
        self.core, self.inbox, self.guard = core, inbox, core.guard
        self.law = (core.P, core.S, core.coef, core.T, core.ix)
        self.grd = core.guard.arrays()
        self.pub = np.zeros(HEADER.size + 8 * int(self.ni[NI.nsent]), np.uint8)
        self.pub[:8] = np.frombuffer(HEADER.pack(MAGIC, VERSION, kind_of(core.name, cfg.scheme),
                                                 SENDER_IDS[core.name], 0, 0, 0)[:8], np.uint8)
        self.chk = (check.idx, check.lim)
        n = len(inbox.peers)
        self.lk = (np.zeros(n, np.int64), np.zeros(n, np.int64))
        self.table = self.address_table(self.ni, row, self.law, self.channels(), self.grd, self.pub)

    def address_table(self, ni, row, law, ch, grd, pub) -> AddressTable:
        """NODE_TABLE's table of these arrays (this node's, or a warm-up's copies) and of its own
        check and link arrays."""
        return AddressTable(NODE_TABLE, [ni, row, *law, ch[0], *ch[3:], *grd, pub, *self.chk, *self.lk])

    def channels(self) -> tuple:
        return self.inbox.arrays.kernel_args()       # fresh: a line may have grown

    def step(self, t_ns: int, obs: np.ndarray, tr: np.ndarray) -> int:
        while True:
            with self.inbox.lock:                   # (a delivery may grow the line: read lq, lb inside)
                a = self.inbox.arrays
                v = self.step_at(t_ns, obs, tr, a.lq, a.lb, self.table.tab)
            if v != POLL_AGAIN:
                return v
            self.inbox.drain()
