"""Deterministic single-process lock-step runner: the three nodes' loops on a simulated clock,
exchanging encoded messages through an in-memory bus and the receivers' delay lines.

Each tick k (t = k Ts): every node's `NodeLoop.step` polls its inbox (messages released at or
before t), steps, publishes, records and advances its device; then the bus delivers the
tick's publications. A message published at tick k is therefore visible from tick
k + max(1, ceil(d / Ts)) on. Same config and seed: the same bits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dualtele.config import MAX_TICKS, ConfigError, Experiment, base_dir_of
from dualtele.devices.sim import SimMasterDevice, SimSlaveRobot
from dualtele.io.chunkwriter import write_problem
from dualtele.io.rundir import check_run_dir
from dualtele.io.timeseries import Columns, RecordError, Recorder
from dualtele.jit import compile_finished
from dualtele.nodes.schemes import make_master, make_slave
from dualtele.runtime import policy
from dualtele.runtime.loop import NodeLoop
from dualtele.runtime.policy import SPAN_END
from dualtele.runtime.system import System, compiled_only
from dualtele.topology import NODES
from dualtele.transport.delay import seconds_to_ns
from dualtele.transport.memory import MemoryBus


class RunInterrupted(Exception):
    """Ctrl-C during a lock-step run: every recorded row is on disk, metrics.json is not."""


class RunWriteFailed(Exception):
    """A run folder's file could not be written (a full disk): the run stopped there; the time
    series keep their complete rows, metrics.json is not written (the message says so)."""


def check_in_memory(cfg: Experiment) -> None:
    """The lock-step runner keeps every recorded row in memory: refuse a run beyond MAX_TICKS rows."""
    rows = cfg.timing.n_ticks // cfg.output.decimate + 1
    if rows > MAX_TICKS:
        raise ConfigError(f"timing: duration / Ts = {cfg.timing.n_ticks:.3g} ticks, {rows:.3g} recorded rows: more "
                          f"than the lock-step runner keeps in memory ({MAX_TICKS:.0e} rows); shorten the run, raise "
                          f"timing.Ts or output.decimate, or run the three node processes (`dualtele launch`), which "
                          f"stream their rows to disk")


@dataclass
class RunResult:
    metrics: dict
    data: dict                           # node -> column -> values
    out_dir: Path | None = None
    timing: dict = field(default_factory=dict)


def build_nodes(cfg: Experiment, clocks=None):
    """The masters' devices (each master's `device.driver`: the simulated device, or a haptic
    driver behind devices/hardware.py), the simulated slave and the three nodes of the
    config's scheme, seeded per node from the config's seed. A haptic device opens on first
    use, so a node process opens only its own. `clocks()`: a new clock (ns) for each haptic
    adapter (None: the host's monotonic clock, as a node process runs; the lock-step runner
    gives each its own tick clock)."""
    seed = cfg.timing.seed
    base = base_dir_of(cfg)
    devs = {m: master_device(cfg, m, np.random.default_rng([seed, i]), base, clocks) for i, m in ((1, "m1"), (2, "m2"))}
    devs["slave"] = SimSlaveRobot(cfg.slave, cfg.env, cfg.timing, np.random.default_rng([seed, 3]))
    nodes = {
        "m1": make_master(cfg, "m1", devs["m1"]),
        "m2": make_master(cfg, "m2", devs["m2"]),
        "slave": make_slave(cfg, devs["slave"]),
    }
    return devs, nodes


def master_device(cfg: Experiment, name: str, rng, base, clocks=None):
    """One master's device as its `device.driver` selects it."""
    mc = getattr(cfg, name)
    if mc.device.driver == "replay":           # operators on the simulated device (docs/operators.md)
        from dualtele.devices.replay import ReplayMasterDevice
        return ReplayMasterDevice(mc, name, cfg.timing, rng, base)
    if mc.device.driver == "pointer":
        from dualtele.devices.pointer import PointerMasterDevice
        return PointerMasterDevice(mc, name, cfg.timing, rng)
    if mc.device.haptic:
        from dualtele.devices.hardware import HardwareMaster
        return HardwareMaster(mc, cfg.timing.Ts, clocks() if clocks is not None else None)
    return SimMasterDevice(mc, cfg.timing, rng, base)


def check_lockstep(cfg: Experiment) -> None:
    """The lock-step runner's simulated clock cannot drive a device that needs the wall clock."""
    from dualtele.devices.registry import WALL_CLOCK
    wall = [f"{m}.device.driver: {d}" for m in ("m1", "m2") if (d := getattr(cfg, m).device.driver) in WALL_CLOCK]
    if wall:
        raise ConfigError(f"{'; '.join(wall)}: the lock-step runner (`dualtele run`, sweeps) runs on a simulated "
                          f"clock, and a haptic device or a live operator needs the wall clock; run the three node "
                          f"processes (`dualtele launch`), or use driver sim, fake or replay here")


def build_loops(cfg: Experiment, publish, recorders: dict | None = None, observers=(),
                warm: bool = True) -> dict[str, NodeLoop]:
    """The three nodes' loops on the simulated clock (recorders: node -> Recorder, or None;
    `warm`: see NodeLoop)."""
    from dualtele.devices.hardware import TickClock
    check_lockstep(cfg)
    devs, nodes = build_nodes(cfg, lambda: TickClock(cfg.timing.Ts))
    return {n: NodeLoop(cfg, nodes[n], devs[n], publish,
                        recorders[n].append if recorders else None, observers, warm=warm) for n in NODES}


def run(cfg: Experiment, out_dir: Path | None = None, overwrite: bool = False,
        progress: bool = False, observers=(), tamper=None, ready=None, summary: bool = True,
        channels: bool = True) -> RunResult:
    """Run the experiment; write the run folder if out_dir is given. `observers` are objects
    with on_row(node, row, columns) / close() (e.g. the Rerun logger). `tamper(sender, t_ns,
    payload) -> payload | None` (fault-injection tests) may change or drop a publication.
    `ready()` is called once the loops are built (the kernels compiled), before anything is
    written; what it raises ends the run there. `summary` False (a run read for its time series
    alone, e.g. a free response): no metrics beyond `diverged`, the runner and safety facts;
    `channels` False: no per-channel statistics in the metrics (`channels` is empty)."""
    from dualtele.io.outputs import RunWriter

    check_in_memory(cfg)
    check_lockstep(cfg)
    if out_dir is not None:
        check_run_dir(out_dir, overwrite)      # a folder that cannot take the run: said before the compile
    n_ticks = cfg.timing.n_ticks
    Ts_ns = seconds_to_ns(cfg.timing.Ts)
    dec = cfg.output.decimate
    cap = n_ticks // dec + 2
    cols = {n: Columns.of(n, cfg.scheme) for n in NODES}
    bus = MemoryBus(tamper=tamper)
    loops = build_loops(cfg, bus.publish, None, observers, warm=False)
    order = [loops[n] for n in NODES]
    if compiled_only(order, tamper) is None:
        system = System(loops, Ts_ns)          # compiles the fast path's kernels on a first run
    else:
        system = None
        for lp in order:
            lp.warm_up()                       # the per-tick shell's kernels
    compile_finished()                     # the kernels are loaded: say how long a cold compile took
    if ready is not None:
        ready()                  # nothing is written before this (e.g. the CLI's Ctrl-C during the compile)
    writer = RunWriter(cfg, out_dir, overwrite) if out_dir is not None else None
    recorders = _recorders(writer, cols, cap)
    for n, lp in loops.items():
        lp.record = recorders[n].append
    bus.attach({n: lp.inbox for n, lp in loops.items()})
    bar = _bar(cfg) if progress else None
    diverged = None
    safety_stop = None
    failed = None
    for lp in order:
        lp.enable()
    t0 = time.perf_counter()
    k = 0
    try:
        while k <= n_ticks:            # k: the next tick to run
            last, k_next, diverged, safety_stop, commit = _advance(system, order, bus, k, n_ticks, Ts_ns,
                                                                   observers)
            if diverged or safety_stop:
                k = last               # the run's last tick
                break
            if writer is not None and commit:
                writer.commit()        # the run has started (idempotent): an earlier one set aside goes
                if failed := writer.failure():
                    k = last
                    break              # a full disk: stop here, say so below
            k = k_next + (system is None)
            if system is not None:
                system.raise_deferred()    # a Ctrl-C held back while the span was handed out: k is whole
            if bar is not None:
                bar.update(min(k, n_ticks) - bar.n)
        k = min(k, n_ticks)
    except KeyboardInterrupt:
        _interrupted(writer, recorders, k, dec, cfg.timing.Ts, out_dir)
    finally:
        for lp in order:
            lp.disable()
        if bar is not None:
            bar.close()
        for ob in observers:
            ob.close()
    if failed is not None:
        _write_failed(writer, failed, k * cfg.timing.Ts)
    wall = time.perf_counter() - t0
    data = {n: recorders[n].data() for n in NODES}
    timing = {"wall_s": wall, "ticks": k + 1, "real_time_factor": (k + 1) * cfg.timing.Ts / wall if wall else None}
    metrics = _metrics(cfg, data, order, diverged, safety_stop, timing, summary, channels)
    if writer is not None:
        try:
            writer.finish(data, metrics)
        except OSError as e:           # RecordError included: the last rows, the figures or metrics.json
            _write_failed(writer, str(e) if isinstance(e, RecordError) else write_problem(Path(e.filename or out_dir), e),
                          k * cfg.timing.Ts)
    return RunResult(metrics, data, out_dir, timing)


def _recorders(writer, cols: dict, cap: int) -> dict:
    """Each node's recorder: the run folder's (its files started), or in memory."""
    from dualtele.io.outputs import StartFailed
    try:
        return writer.start(cols, cap) if writer else {n: Recorder(cols[n], cap) for n in NODES}
    except StartFailed as e:
        raise RunWriteFailed(f"{e}: nothing was run (the folder is as it was)") from None
    except KeyboardInterrupt:
        writer.abandon()
        raise RunInterrupted("interrupted before the start; nothing was run") from None


def _interrupted(writer, recorders: dict, k: int, dec: int, Ts: float, out_dir):
    """Ctrl-C at tick k: keep the ticks before it, whole, on disk; say where the run stopped."""
    if writer is not None and k == 0:
        writer.abandon()                     # not a tick ran: nothing of this run is left
        raise RunInterrupted("interrupted before the first tick; nothing was run") from None
    for r in recorders.values():
        r.truncate((k + dec - 1) // dec)     # keep the ticks before the interrupted one, whole
    where = f" ({out_dir}: time series up to t = {k * Ts:.3f} s, no metrics.json)" if writer else ""
    if writer is not None:
        try:
            writer.close_series()            # every row recorded so far goes to disk
        except RecordError as e:
            where = f" ({e}; the time series keep their complete rows; no metrics.json)"
    raise RunInterrupted(f"interrupted at t = {k * Ts:.3f} s{where}") from None


def _metrics(cfg, data: dict, order, diverged, safety_stop, timing: dict, summary: bool, channels: bool) -> dict:
    """metrics.json of a lock-step run: the objectives (`summary`), the channels' statistics
    (`channels`), the runner's facts and each node's safety record."""
    from dualtele.io.metrics import compute_metrics
    metrics = (compute_metrics(data, cfg.limits.warmup, cfg.hash(), diverged, cfg.limits.saturation) if summary
               else {"diverged": diverged})
    metrics["channels"] = {}
    for lp in order if summary and channels else ():
        metrics["channels"].update(lp.inbox.delay_stats())
    metrics["runner"] = {"kind": "lockstep", "complete": safety_stop is None and diverged is None, **timing}
    metrics["safety"] = {"stop": safety_stop, **{lp.node: lp.guard.summary() for lp in order}}
    if safety_stop:                    # cut short by the guard (a lost peer): no verdict of a whole run
        metrics["within_limits"] = False
    for lp in order:
        metrics["safety"][lp.node]["drops"] = {p: dict(ch.drops) for p, ch in lp.inbox.channels.items()}
    return metrics


def _bar(cfg):
    """A progress bar, only for runs expected to take more than a few seconds."""
    n_ticks = cfg.timing.n_ticks
    if n_ticks * (15e-6 + 3e-6 * cfg.timing.substeps) <= 3.0:
        return None
    from tqdm import tqdm
    return tqdm(total=n_ticks, unit="tick", desc=cfg.name, mininterval=0.5)


def _advance(system, order, bus, k: int, n_ticks: int, Ts_ns: int, observers):
    """Run from tick k: a span of ticks in the compiled fast path (`system`), else one tick of
    the per-tick loop -> (the last tick run, the next tick, diverged, safety stop, whether to
    commit the writer now)."""
    diverged = safety_stop = None
    if system is not None:
        k_next, why, node, code = system.span(k, n_ticks + 1, observers)
        last = k_next - 1
        if why == SPAN_END.diverged:
            diverged = policy.at(last * Ts_ns, order[node].check(order[node].row))
        elif why == SPAN_END.stop:
            safety_stop = policy.stop_words(order[node], code, last * Ts_ns)
        return last, k_next, diverged, safety_stop, True
    ended = _tick(order, bus, k * Ts_ns)
    if ended:
        diverged, safety_stop = ended
    return k, k, diverged, safety_stop, k % 64 == 0


def _tick(order, bus, t_ns: int):
    """One tick of the per-tick loop: None, or (diverged, safety stop) when the run ends here."""
    diverged = None
    for lp in order:
        diverged = policy.divergence(t_ns, lp.step(t_ns), diverged)
    if diverged:
        return diverged, None
    bus.flush()
    stop = policy.safety_stop(order, t_ns)         # e.g. safety.on_stale = stop and a peer went silent
    return (None, stop) if stop else None


def _write_failed(writer, why: str, t: float):
    try:
        writer.close_series()
    except OSError:
        pass
    rows = ", ".join(f"{n} {r}" for n, r in writer.rows_written().items())
    raise RunWriteFailed(f"{why} at t = {t:.3f} s: stopped; the time series keep their complete rows ({rows}); "
                         f"no metrics.json") from None
