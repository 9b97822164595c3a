"""One node's tick, the same under both clocks — the I/O shell around the compiled node step
(runtime/step.py `node_step`): the device's reading (and the Python-only part of the node's
tick, the node's `sense`), the node step (poll and admit, guard, law, publish block,
record decision, divergence check), the command to the device, the publication on the bus,
the recorder and the observers, the device's advance.

The lock-step runner drives three of them on a simulated clock (or steps them compiled, in
chunks: runtime/system.py); the process runner drives one paced by the wall clock
(runtime/realtime.py), enables its device before the first tick, ramps it out at a stop
(`begin_stop`, then `stop_ticks` more steps) and disables it at the end. Neither the clock
nor run statistics live here: `step` is given the time.
"""

from __future__ import annotations

import numpy as np

from dualtele.io.timeseries import Columns
from dualtele.messages.admission import rule_from_config
from dualtele.messages.validate import limit_vectors
from dualtele.network.model import link_model
from dualtele.runtime.step import NI, NOT_RECORDED, NodeArrays
from dualtele.safety.divergence import DivergenceCheck
from dualtele.topology import ROLE, layout, peers
from dualtele.transport.inbox import Inbox


def make_inbox(cfg, node: str, row: np.ndarray | None = None, measure_only: bool = False) -> Inbox:
    """The node's inbox: per incoming channel its model (`network`, else the constant delay of
    `delays`), the magnitude limits and the admission rule of `cfg.safety` for `cfg.scheme`'s
    messages; `row`: the node's signal vector to write the received blocks into.
    `measure_only` (netem mode: the kernel impairs the links): the shim adds nothing and only
    draws the model's delays to compare with."""
    lay = layout(node, cfg.scheme)
    return Inbox(node, {p: link_model(cfg, p, node, measure_only) for p in peers(node)},
                 limit_vectors(cfg.safety, cfg.scheme), rule_from_config(cfg), with_error=not measure_only,
                 scheme=cfg.scheme, row=row, rxcols=None if row is None else [lay.rx[p].seq for p in peers(node)])


_STEP_WARM = False


class NodeLoop:
    """`core`: a node object of the scheme (nodes/schemes.py); `publish(sender, payload,
    t_ns)`: the bus; `record(row)`: the recorder's append (every `decimate`-th tick);
    `observers`: on_row(node, row, columns) (e.g. the Rerun logger) on recorded rows, and
    on_timing(node, values) with `step(..., wall_ns=...)`; `measure_only`: see make_inbox.
    `warm` False: the kernels are loaded (or compiled) at the first `step`, not here: for the
    lock-step runner, whose simulated clock does not care and whose compiled fast path, when it
    runs, never calls this loop's step (a cold first run need not compile both)."""

    def __init__(self, cfg, core, device, publish, record=None, observers=(), measure_only: bool = False,
                 warm: bool = True):
        self.node = node = core.name
        self.core, self.device, self.guard = core, device, core.guard
        self.layout = lay = layout(node, cfg.scheme)
        self.columns = Columns.of(node, cfg.scheme)
        self.row = np.zeros(len(lay))                    # the node's signal vector
        self.inbox = make_inbox(cfg, node, self.row, measure_only)
        self.links = self.inbox.links
        self.publish = publish
        self.record = record
        self.observers = list(observers)
        self.timing_obs = [ob for ob in self.observers if hasattr(ob, "on_timing")]
        self.check = DivergenceCheck(cfg, node)
        self.arrays = NodeArrays(cfg, core, self.row, self.inbox, self.check)
        self.cmd = core.cmd
        self.command = device.command_force if ROLE[node] == "master" else device.command_torque
        self.decimate = cfg.output.decimate
        self.stop_ticks = max(1, int(round(cfg.safety.stop_ramp / cfg.timing.Ts)))
        self._wall_prev: int | None = None
        self._peers = peers(node)
        if warm:
            self.warm_up()

    @property
    def k(self) -> int:
        """Ticks stepped."""
        return int(self.arrays.ni[0])

    @property
    def seq(self) -> int:
        return int(self.arrays.ni[1])

    def warm_up(self) -> None:
        """Load every kernel the tick calls (from the on-disk cache, or compile it) before the
        clock starts: the first call of each costs tens of milliseconds, which would otherwise
        land on the first tick, or the first message's."""
        global _STEP_WARM
        self.core.warm_up(self.row)
        if hasattr(self.device, "warm_up"):
            self.device.warm_up()
        if _STEP_WARM:               # loaded in this process already (the same types for every node and scheme)
            return
        _STEP_WARM = True
        self.inbox.warm_up()
        a = self.arrays
        saved = [x.copy() for x in (a.ni, self.row, *a.law[:4], *a.grd)]
        chans = [np.zeros(x.shape, x.dtype) for x in a.channels()]     # blank (nothing held), pages untouched
        obs, tr = self.device.observe(), self.device.truth()
        tab = a.address_table(saved[0], saved[1], tuple(saved[2:6]) + (a.law[4],), chans, saved[6:9], a.pub.copy())
        a.step_at(0, obs.copy(), (tr if tr is not None else np.zeros(8)).copy(), chans[1], chans[2], tab.tab)

    def enable(self) -> None:
        """Power the device before the first tick."""
        self.device.enable()

    def begin_stop(self, why: str) -> None:
        """Ramp out from the next tick on: `stop_ticks` more ticks (safety.stop_ramp), the last
        one commanding zero and recorded whatever the decimation; `ramping` says when it is done."""
        self.guard.begin_stop(why, self.stop_ticks)

    @property
    def ramping(self) -> bool:
        """A stop ramp has begun and has ticks still to run."""
        return self.guard.stopping is not None and self.guard.ramp_left > 0

    def disable(self) -> None:
        """Zero the device's command and switch it off (the end of every run, also after a failure)."""
        self.device.disable()

    def step(self, t_ns: int, wall_ns: int | None = None) -> str | None:
        """One tick at experiment time t_ns; returns why the run diverged at this tick, if it did.
        `wall_ns`: the tick's start on the host clock (processes), for the timing observers."""
        obs, tr = self.core.sense()
        verdict = self.arrays.step(t_ns, obs, tr)
        row = self.row
        self.command(row[self.cmd])
        self.publish(self.node, self.arrays.pub.tobytes(), t_ns)
        if self.arrays.ni[NI.rej]:               # the poll held rejected messages: name them
            self.inbox.drain()
        why = None
        period = None
        if wall_ns is not None:
            prev, self._wall_prev = self._wall_prev, wall_ns
            period = (wall_ns - prev) * 1e-9 if prev is not None else float("nan")
        if verdict != NOT_RECORDED:
            if self.record is not None:
                self.record(row)
            if self.timing_obs and period is not None:
                self._timing(period)
            for ob in self.observers:
                ob.on_row(self.node, row, self.columns)
            if verdict != -1:
                why = self.check(row)
        self.device.advance()
        return why

    def _timing(self, period: float) -> None:
        """This tick's period and each channel's newest send-to-release delay [s]."""
        tv = {"period": period}
        for p in self._peers:
            dl = self.inbox.channels[p].last_delay_ns
            tv[f"delay/{p}"] = dl * 1e-9 if dl is not None else float("nan")
        for ob in self.timing_obs:
            ob.on_timing(self.node, tv)
