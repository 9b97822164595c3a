"""One node's tick, the same under both clocks: `NodeLoop.step(t_ns)` polls the inbox, runs
the node's compiled tick, encodes and publishes its message, records, checks, and advances
the device. The lock-step runner drives three of them on a simulated clock; the process
runner drives one paced by the wall clock (runtime/realtime.py), enables its device before
the first tick, ramps it out at a stop (`begin_stop`, then `stop_ticks` more steps) and
disables it at the end. Neither the clock nor run statistics live here: `step` is given the
time, and the process runner keeps its timing in its own accumulator (runtime/tickstats.py).
"""

from __future__ import annotations

import numpy as np

from dualtele.io.timeseries import Columns
from dualtele.messages.codec import Encoder
from dualtele.messages.admission import rule_from_config
from dualtele.messages.validate import first_beyond, limit_vectors
from dualtele.safety.divergence import DivergenceCheck, row_beyond
from dualtele.topology import layout, peers
from dualtele.network.model import link_model
from dualtele.transport.inbox import Inbox


def make_inbox(cfg, node: str, blocks: dict | None = None, measure_only: bool = False) -> Inbox:
    """The node's inbox: per incoming channel its model (`network`, else the constant delay of
    `delays`), the magnitude limits and the admission rule of `cfg.safety` for `cfg.scheme`'s
    messages; `blocks` (peer -> view of the node's vector) to write into. `measure_only` (netem
    mode: the kernel impairs the links): the shim adds nothing and only draws the model's
    delays to compare with."""
    return Inbox(node, {p: link_model(cfg, p, node, measure_only) for p in peers(node)},
                 limit_vectors(cfg.safety, cfg.scheme), blocks, rule_from_config(cfg), with_error=not measure_only,
                 scheme=cfg.scheme)


class NodeLoop:
    """`core`: a MasterNode or SlaveNode; `publish(sender, payload, t_ns)`: the bus; `record(row)`:
    the recorder's append (every `decimate`-th tick); `observers`: on_row(node, row, columns)
    (e.g. the Rerun logger) on recorded rows, and on_timing(node, values) with `step(...,
    wall_ns=...)`; `measure_only`: see make_inbox."""

    def __init__(self, cfg, core, device, publish, record=None, observers=(), measure_only: bool = False):
        self.node = node = core.name
        self.core, self.device, self.guard = core, device, core.guard
        self.layout = lay = layout(node, cfg.scheme)
        self.columns = Columns.of(node, cfg.scheme)
        self.row = np.zeros(len(lay))                    # the node's signal vector
        blocks = {p: self.row[lay.rx[p].seq:lay.rx[p].payload.stop] for p in peers(node)}
        self.inbox = make_inbox(cfg, node, blocks, measure_only)
        self.links = self.inbox.links
        self.publish = publish
        self.encode = Encoder(node, cfg.scheme)
        self.sent = lay.sent
        self.sat = lay["saturated"]
        self.record = record
        self.observers = list(observers)
        self.timing_obs = [ob for ob in self.observers if hasattr(ob, "on_timing")]
        self.check = DivergenceCheck(cfg, node)
        self.decimate = cfg.output.decimate
        self.stop_ticks = max(1, int(round(cfg.safety.stop_ramp / cfg.timing.Ts)))
        self.k = 0                                       # ticks stepped
        self.seq = 0
        self._wall_prev: int | None = None
        self._peers = peers(node)
        self.warm_up()

    def warm_up(self) -> None:
        """Load every kernel the tick calls (from the on-disk cache, or compile it) before the
        clock starts: the first call of each costs tens of milliseconds, which would otherwise
        land on the first tick, or the first message's."""
        self.core.warm_up(self.row)
        if hasattr(self.device, "warm_up"):
            self.device.warm_up()
        self.inbox.warm_up()
        first_beyond(np.frombuffer(bytes(8), dtype="<f8"), np.ones(1))     # the codec's check of a bad message
        row_beyond(self.row.copy(), self.check.idx, self.check.lim)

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
        self.inbox.poll(t_ns)
        guard, row = self.guard, self.row
        was_safe = guard.safe
        g = guard.update(t_ns, self.links)
        self.core.tick(t_ns, row, g, guard.safe and not was_safe)
        if row[self.sat] > 0.0:
            guard.limited += 1
        self.seq += 1
        self.publish(self.node, self.encode(self.seq, t_ns, row[self.sent]), t_ns)
        why = None
        period = None
        if wall_ns is not None:
            prev, self._wall_prev = self._wall_prev, wall_ns
            period = (wall_ns - prev) * 1e-9 if prev is not None else float("nan")
        if self.k % self.decimate == 0 or (self.guard.stopping is not None and self.guard.ramp_left == 0):
            if self.record is not None:
                self.record(row)
            if self.timing_obs and period is not None:
                self._timing(period)
            for ob in self.observers:
                ob.on_row(self.node, row, self.columns)
            why = self.check(row)
        self.k += 1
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
