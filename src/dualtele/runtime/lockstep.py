"""Deterministic single-process lock-step runner: the three nodes on a simulated clock,
exchanging encoded messages through an in-memory bus and the receivers' delay lines.

Each tick k (t = k Ts): every node polls its inbox (messages released at or before t), every
node steps and publishes, then every device advances by Ts. A message published at tick k is
therefore visible from tick k + max(1, ceil(d / Ts)) on. Same config and seed: the same bits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dualtele.config import Experiment, base_dir_of
from dualtele.devices.sim import SimMasterDevice, SimSlaveRobot
from dualtele.messages.codec import encode
from dualtele.messages.types import NODES
from dualtele.nodes.master import MasterNode
from dualtele.nodes.slave import SlaveNode
from dualtele.transport.delay import channel_delay, seconds_to_ns
from dualtele.transport.inbox import Inbox
from dualtele.transport.memory import MemoryBus


class RunInterrupted(Exception):
    """Ctrl-C during a lock-step run: every recorded row is on disk, metrics.json is not."""


@dataclass
class RunResult:
    metrics: dict
    data: dict                           # node -> column -> values
    out_dir: Path | None = None
    timing: dict = field(default_factory=dict)


def build_nodes(cfg: Experiment):
    """Simulated devices and the three nodes, seeded per node from the config's seed."""
    seed = cfg.timing.seed
    base = base_dir_of(cfg)
    devs = {
        "m1": SimMasterDevice(cfg.m1, cfg.timing, np.random.default_rng([seed, 1]), base),
        "m2": SimMasterDevice(cfg.m2, cfg.timing, np.random.default_rng([seed, 2]), base),
        "slave": SimSlaveRobot(cfg.slave, cfg.env, cfg.timing, np.random.default_rng([seed, 3])),
    }
    nodes = {
        "m1": MasterNode(cfg, "m1", devs["m1"]),
        "m2": MasterNode(cfg, "m2", devs["m2"]),
        "slave": SlaveNode(cfg, devs["slave"]),
    }
    return devs, nodes


def make_inbox(cfg: Experiment, node: str, validate=None) -> Inbox:
    """The node's inbox; `validate` defaults to the magnitude limits of `cfg.safety`."""
    if validate is None:
        from dualtele.messages.validate import make_validator
        validate = make_validator(cfg.safety)
    return Inbox(node, {p: seconds_to_ns(channel_delay(cfg.delays, p, node)) for p in NODES if p != node},
                 validate=validate)


class DivergenceCheck:
    """Cheap per-row check: recorded position and force magnitudes inside the limits, finite."""

    def __init__(self, cfg: Experiment, node: str, columns):
        self.node, self.columns = node, columns
        self.fname = "F_h" if node != "slave" else "F_e"
        self.pos = columns.slices["x"]
        fs = [columns.slices[self.fname], columns.slices[self.fname + "_hat"]]     # estimates may diverge too
        self.force = np.r_[fs[0], fs[1]]
        self.lim_x, self.lim_f = cfg.limits.position, cfg.limits.force
        self.idx = np.r_[self.pos, self.force]
        self.lim = np.r_[np.full(2, self.lim_x), np.full(len(self.force), self.lim_f)]

    def __call__(self, row: np.ndarray) -> str | None:
        total = row.sum()
        if (np.abs(row[self.idx]) <= self.lim).all() and total - total == 0.0:   # the common case, fast
            return None
        mx = float(np.max(np.abs(row[self.pos])))
        mf = float(np.max(np.abs(row[self.force])))
        if mx <= self.lim_x and mf <= self.lim_f:      # False for NaN as well
            bad = [n for n, v in zip(self.columns.names, row) if not np.isfinite(v)]
            return f"{self.node}: non-finite {', '.join(bad[:4])}"
        if not mx <= self.lim_x:
            return f"{self.node}: |x| = {mx:.3g} m beyond limits.position {self.lim_x} m"
        return f"{self.node}: |{self.fname}| or its estimate = {mf:.3g} N beyond limits.force {self.lim_f} N"


def run(cfg: Experiment, out_dir: Path | None = None, overwrite: bool = False,
        progress: bool = False, observers=(), tamper=None) -> RunResult:
    """Run the experiment; write the run folder if out_dir is given. `observers` are objects
    with on_row(node, row, columns) / close() (e.g. the Rerun logger). `tamper(sender, t_ns,
    payload) -> payload | None` (fault-injection tests) may change or drop a publication."""
    from dualtele.io.outputs import RunWriter

    writer = RunWriter(cfg, out_dir, overwrite) if out_dir is not None else None
    devs, nodes = build_nodes(cfg)
    inboxes = {n: make_inbox(cfg, n) for n in NODES}
    bus = MemoryBus(inboxes)
    n_ticks = cfg.timing.n_ticks
    Ts_ns = seconds_to_ns(cfg.timing.Ts)
    dec = cfg.output.decimate
    recorders = {n: (writer.recorder(n, nodes[n].columns, n_ticks // dec + 2) if writer
                     else _memory_recorder(nodes[n].columns, n_ticks // dec + 2)) for n in NODES}
    checks = {n: DivergenceCheck(cfg, n, nodes[n].columns) for n in NODES}
    bar = None
    # a bar only for runs expected to take more than a few seconds (~0.15 ms a tick plus
    # ~0.03 ms a physics substep on this project's reference machine)
    if progress and n_ticks * (150e-6 + 30e-6 * cfg.timing.substeps) > 3.0:
        from tqdm import tqdm
        bar = tqdm(total=n_ticks, unit="tick", desc=cfg.name, mininterval=0.5)
    diverged = None
    safety_stop = None
    t0 = time.perf_counter()
    k = 0
    try:
        for k in range(n_ticks + 1):
            t_ns = k * Ts_ns
            peers = {n: inboxes[n].poll(t_ns) for n in NODES}
            record = (k % dec) == 0
            for n in NODES:
                row = recorders[n].next_row() if record else None
                msg = nodes[n].tick(t_ns, peers[n], row, links=inboxes[n].links())
                payload = encode(msg)
                if tamper is not None:
                    payload = tamper(n, t_ns, payload)
                if payload is not None:
                    bus.publish(n, payload, t_ns)
                if record:
                    for ob in observers:
                        ob.on_row(n, row, nodes[n].columns)
                    why = checks[n](row)
                    if why and diverged is None:
                        diverged = f"t = {t_ns * 1e-9:.3f} s: {why}"
            if diverged:
                break
            stop = next((f"{n}: {r}" for n in NODES if (r := nodes[n].guard.stop_reason(t_ns))), None)
            if stop:                   # e.g. safety.on_stale = stop and a peer went silent
                safety_stop = f"t = {t_ns * 1e-9:.3f} s: {stop}"
                break
            for d in devs.values():
                d.advance()
            if bar is not None and k % 1000 == 0:
                bar.update(min(1000, n_ticks - bar.n))
    except KeyboardInterrupt:
        for r in recorders.values():
            r.truncate((k + dec - 1) // dec)     # keep the ticks before the interrupted one, whole
        if writer is not None:
            writer.close_series()                # every row recorded so far goes to disk
        where = f" ({out_dir}: time series up to t = {k * cfg.timing.Ts:.3f} s, no metrics.json)" if writer else ""
        raise RunInterrupted(f"interrupted at t = {k * cfg.timing.Ts:.3f} s{where}") from None
    finally:
        if bar is not None:
            bar.close()
        for ob in observers:
            ob.close()
    wall = time.perf_counter() - t0
    data = {n: recorders[n].data() for n in NODES}
    from dualtele.io.metrics import compute_metrics
    metrics = compute_metrics(data, cfg.limits.warmup, cfg.hash(), diverged, cfg.limits.saturation)
    metrics["channels"] = {}
    for n in NODES:
        metrics["channels"].update(inboxes[n].delay_stats())
    timing = {"wall_s": wall, "ticks": k + 1, "real_time_factor": (k + 1) * cfg.timing.Ts / wall if wall else None}
    metrics["runner"] = {"kind": "lockstep", **timing}
    metrics["safety"] = {"stop": safety_stop, **{n: nodes[n].guard.summary() for n in NODES}}
    for n in NODES:
        metrics["safety"][n]["drops"] = {p: dict(ch.drops) for p, ch in inboxes[n].channels.items()}
    if writer is not None:
        writer.finish(data, metrics)
    return RunResult(metrics, data, out_dir, timing)


def _memory_recorder(columns, capacity):
    from dualtele.io.timeseries import Recorder
    return Recorder(columns, capacity, None)
