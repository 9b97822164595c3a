"""The three nodes and their simulated devices stepped by one compiled call over a span of
ticks (`run_ticks`): per tick, each node in the order m1, m2, slave runs its compiled step
(runtime/step.py `node_step`), commands its device, records, advances its plant; then every
publication is delivered into the other two nodes' delay lines (transport/channel.py `offer`,
the channel models' `decide` included); then the stop policy (runtime/policy.py). The same
loop is the lock-step runner's fast path (runtime/lockstep.py, in chunks handed to the
recorder and the observers in between) and a batched run (batch/runner.py, one run per call
on a thread of its own: the kernel lets go of the interpreter lock).

A span ends early, before a tick, when a delay line has no room for the tick's copies or a
guard's event queue is nearly full (the caller grows the lines, drains the events and steps
on); after a tick, when a recorded row left the limits or a node asks to stop.
`System` packs the arrays from the lock-step runner's loops and devices (runtime/loop.py,
devices/sim.py) and keeps those objects true between spans.
"""

from __future__ import annotations

import signal
import threading

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.devices.plant import plant_advance
from dualtele.jit import kernel
from dualtele.runtime.policy import SPAN_END, stop_check  # noqa: F401
from dualtele.runtime.step import node_views, NI, NOT_RECORDED, POLL_AGAIN, for_scheme, node_step
from dualtele.safety.state import GI, N_EV
from dualtele.transport.channel import CI, offer

SPAN_OUT = Block("span outcome", (              # run_ticks' out (int64)
    Field("next", 1, "-", "the next tick"),
    Field("exit", 1, "-", "why the span ended (SPAN_END)"),
    Field("node", 1, "-", "the node that diverged or asked to stop (-1: none)"),
    Field("code", 1, "-", "its stop code (safety/state.py STOP_*)"),
))
RO = SPAN_OUT.at


@kernel(inline=True)
def _room(nd):
    """SPAN_END.span when the node's lines have room for a tick's copies and its event queue for
    a tick's events, else why not."""
    ci, lq = nd[3][0], nd[3][1]
    for q in range(ci.shape[0]):
        if ci[q, CI.count] + 2 > lq.shape[1]:
            return SPAN_END.grow
    if nd[4][0][GI.nev] > N_EV - 8:
        return SPAN_END.events
    return SPAN_END.span


@kernel(inline=True)
def _node_tick(t_ns, j, nd, dv, z, rec, nrec, n):
    """One node's tick j of the span: its step, the command, the record; its device's
    advance. Returns whether the recorded row left the limits."""
    ni, row, law, ch, grd, pub, chk, lk = nd
    coef, dp, lp, st, tm, cmd, obs, tr, rest, exo, i0 = dv
    v = node_step(t_ns, ni, row, law, (obs, tr), ch, grd, pub, chk, lk)
    while v == POLL_AGAIN:                       # (garbage never travels here: counted, unnamed)
        ci = ch[0]
        for q in range(ci.shape[0]):
            ci[q, CI.rej_lost] += ci[q, CI.rej]
            ci[q, CI.rej] = 0
        v = node_step(t_ns, ni, row, law, (obs, tr), ch, grd, pub, chk, lk)
    c0 = ni[NI.cmd0]
    for i in range(ni[NI.ncmd]):
        cmd[i] = row[c0 + i]
    bad = False
    if v != NOT_RECORDED:
        rec[nrec[n]] = row
        nrec[n] += 1
        bad = v != -1
    plant_advance(coef, dp, lp, st, tm, cmd, rest, exo, i0 + j, z[min(j, z.shape[0] - 1)], obs, tr)
    return bad


@kernel(inline=True)
def _deliver(pub, ch, q, t_ns):
    offer(ch[0], ch[1], ch[2], ch[14], ch[15], q, pub, t_ns)


@kernel(nogil=True)
def run_ticks(k0, k1, ts_ns, nodes, devs, route, rec, nrec, noise, out):
    """Ticks k0 .. k1 - 1 (see the module's docstring). nodes[n]: (address table, delay line
    lq, lb) of node n (runtime/step.py `node_views`); devs[n]: (coef, dp, lp, st, tm, cmd, obs, tr, rest, exo, intent
    row of tick k0); noise[n]: the span's sensor-noise rows (one row: noise-free);
    route[n, m]: receiver m's peer index of sender n (-1: itself); rec[n]: the span's
    recorded rows, nrec[n] how many. out: SPAN_OUT (the next tick, why the span ended, ...)."""
    out[RO.exit], out[RO.node], out[RO.code] = SPAN_END.span, -1, 0
    n0 = node_views(nodes[0][0], nodes[0][1], nodes[0][2])     # once a span: no tuple indexed by a variable
    n1 = node_views(nodes[1][0], nodes[1][1], nodes[1][2])     # per tick, and views own no memory: no
    n2 = node_views(nodes[2][0], nodes[2][1], nodes[2][2])     # reference counts per array and tick
    d0, d1, d2 = devs
    r0, r1, r2 = rec
    z0, z1, z2 = noise
    k = k0
    while k < k1:
        why = _room(n0)
        if why == SPAN_END.span:
            why = _room(n1)
        if why == SPAN_END.span:
            why = _room(n2)
        if why != SPAN_END.span:
            out[RO.exit] = why
            break
        t_ns = k * ts_ns
        j = k - k0
        div = -1
        if _node_tick(t_ns, j, n0, d0, z0, r0, nrec, 0):
            div = 0
        if _node_tick(t_ns, j, n1, d1, z1, r1, nrec, 1) and div < 0:
            div = 1
        if _node_tick(t_ns, j, n2, d2, z2, r2, nrec, 2) and div < 0:
            div = 2
        k += 1
        if div >= 0:
            out[RO.exit], out[RO.node] = SPAN_END.diverged, div
            break
        _deliver(n0[5], n1[3], route[0, 1], t_ns)     # the bus: every publication to the other two
        _deliver(n0[5], n2[3], route[0, 2], t_ns)
        _deliver(n1[5], n0[3], route[1, 0], t_ns)
        _deliver(n1[5], n2[3], route[1, 2], t_ns)
        _deliver(n2[5], n0[3], route[2, 0], t_ns)
        _deliver(n2[5], n1[3], route[2, 1], t_ns)
        node, code = stop_check(n0[4][0], n1[4][0], n2[4][0], t_ns)
        if node >= 0:
            out[RO.exit], out[RO.node], out[RO.code] = SPAN_END.stop, node, code
            break
    out[RO.next] = k


SPAN = 4096                 # ticks a span of the lock-step fast path runs at most


def compiled_only(loops, tamper=None) -> str | None:
    """Why the loops need Python every tick (None: they can be stepped by `run_ticks`)."""
    from dualtele.devices.sim import _SimArm
    if tamper is not None:
        return "a tamper hook"
    for lp in loops:
        if not isinstance(lp.device, _SimArm) or lp.device.coef is None or bool(lp.core.python_steps):
            return f"{lp.node}: Pinocchio's terms or a recursive observer (Python per tick)"
        if lp.timing_obs:
            return f"{lp.node}: a timing observer"
    return None


class System:
    """The arrays of three lock-step loops (m1, m2, slave) for `run_ticks`; `span(k0, k1)`
    steps them and brings the Python objects (devices, recorders, observers, events) up to date."""

    def __init__(self, loops, ts_ns: int, span: int = SPAN):
        from dualtele.topology import NODES
        self.loops = [loops[n] for n in NODES]
        self.ts_ns, self.max_span = ts_ns, span
        self._sigint = _DeferSigint()
        self.route = np.full((3, 3), -1, np.int64)
        for n, s in enumerate(NODES):
            for m, lp in enumerate(self.loops):
                if m != n:
                    self.route[n, m] = lp.inbox.peers.index(s)
        self.out = SPAN_OUT.zeros(dtype=np.int64)
        self.nrec = np.zeros(3, np.int64)
        self.rec = tuple(np.zeros((span, len(lp.row))) for lp in self.loops)
        self.run_ticks = for_scheme(run_ticks, self.loops[0].arrays.scheme)    # the scheme's laws bound in
        self.warm_up()

    def warm_up(self) -> None:
        """Load (or compile) the compiled loop now: a span of no ticks."""
        devs, noise, _ = self._devices(0, 0)
        self.run_ticks(0, 0, self.ts_ns, self._nodes(), devs, self.route, self.rec, self.nrec, noise, self.out)

    def _nodes(self) -> tuple:
        """Each node's address table (its arrays, fixed for the run) and delay line (which
        may have grown since the last span)."""
        return tuple((a.table.tab, a.inbox.arrays.lq, a.inbox.arrays.lb) for a in (lp.arrays for lp in self.loops))

    def _devices(self, k0: int, k1: int):
        """The devices' arrays, their noise rows and the intent row of tick k0; k1 cut to what
        the current noise and intent blocks hold."""
        devs, noise = [], []
        for lp in self.loops:
            d = lp.device
            i0, rest, exo = 0, d.rest, d.exo
            if d.intent is not None:
                i0 = d.intent.at(d.k)
                rest, exo = d.rest, d.exo = d.intent.rest, d.intent.exo
                if d.intent.k0 + len(rest) - 1 < d.intent.last:      # not the last block: stop at its end
                    k1 = min(k1, k0 + len(rest) - i0)
            if d.noisy:
                if d._j == len(d._noise):
                    d._noise = d.rng.standard_normal((d._block, 6))
                    d._j = 0
                k1 = min(k1, k0 + len(d._noise) - d._j)
                noise.append(d._noise[d._j:])
            else:
                noise.append(d._noise[:1])
            devs.append((d.coef, d.dp, d.lp, d.st, d.tm, d.cmd, d.obs, d.tr, rest, exo, i0))
        return tuple(devs), tuple(noise), k1

    def span(self, k0: int, k1: int, observers=()) -> tuple[int, int, int, int]:
        """Step ticks k0 .. up to k1 - 1: (next tick, why it ended (runtime/policy.py SPAN_END),
        the node that diverged or asked to stop, the stop code)."""
        k1 = min(k1, k0 + self.max_span)
        devs, noise, k1 = self._devices(k0, k1)
        self.nrec[:] = 0
        self.run_ticks(k0, k1, self.ts_ns, self._nodes(), devs, self.route, self.rec, self.nrec, noise, self.out)
        k, why, node, code = (int(self.out[i]) for i in (RO.next, RO.exit, RO.node, RO.code))
        with self._sigint:           # a Ctrl-C now waits until every node has its span (raise_deferred)
            for lp in self.loops:
                d = lp.device
                d.k += k - k0
                if d.noisy:
                    d._j += k - k0
                lp.guard.drain()
                lp.inbox.drain()
            self._hand_rows(observers)
        if why == SPAN_END.grow:
            for lp in self.loops:
                lp.inbox.arrays.grow()
        return k, why, node, code

    def raise_deferred(self) -> None:
        """A Ctrl-C that came while a span was handed out: act on it now, with the span whole
        (every node's rows, counters and events through the same tick)."""
        self._sigint.fire()

    def _hand_rows(self, observers) -> None:
        if not observers:                         # the recorders take blocks
            for j, lp in enumerate(self.loops):
                rec = getattr(lp.record, "__self__", None)
                if hasattr(rec, "extend"):
                    rec.extend(self.rec[j][:self.nrec[j]])
                elif lp.record is not None:
                    for row in self.rec[j][:self.nrec[j]]:
                        lp.record(row)
            return
        n = int(self.nrec.max(initial=0))
        for i in range(n):
            for j, lp in enumerate(self.loops):
                if i < self.nrec[j]:
                    row = self.rec[j][i]
                    if lp.record is not None:
                        lp.record(row)
                    for ob in observers:
                        ob.on_row(lp.node, row, lp.columns)


class _DeferSigint:
    """Holds a SIGINT back while a span's results are handed out, so that a Ctrl-C never leaves
    one node's rows a span ahead of another's (rows handed to a file's writer stay there);
    `fire()` then runs the handler that was installed. Only the main thread can swap a
    handler: elsewhere (a worker thread) nothing is held."""

    def __init__(self) -> None:
        self.pending = None
        self._held = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            h = signal.getsignal(signal.SIGINT)
            if callable(h):
                self._held = h
                signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum, frame) -> None:
        self.pending = self._held

    def __exit__(self, *exc) -> None:
        if self._held is not None:
            signal.signal(signal.SIGINT, self._held)
            self._held = None

    def fire(self) -> None:
        h, self.pending = self.pending, None
        if h is not None:
            h(signal.SIGINT, None)

