"""Issue 12, section 4: a stop ramps the devices out — the law fades into the safe behaviour,
the whole command fades to zero over safety.stop_ramp, the last command recorded is zero —
and the devices get the enable / disable calls a real driver needs. Driven on the simulated
clock (the three NodeLoops of the lock-step runner), so the ramp's shape is exact."""

from __future__ import annotations

import numpy as np
import pytest

from dualtele.config import load_config
from dualtele.runtime.lockstep import build_loops
from dualtele.topology import NODES
from dualtele.transport.delay import seconds_to_ns
from dualtele.transport.memory import MemoryBus
from mp_helpers import SMOKE

CMD = {"m1": "F_cmd", "m2": "F_cmd", "slave": "tau"}


def drive(cfg, stop_at_s: float):
    """Run the three loops to stop_at_s, ramp them all out; rows per node and the loops."""
    bus = MemoryBus()
    rec = {n: [] for n in NODES}
    loops = build_loops(cfg, bus.publish)
    for n, lp in loops.items():
        lp.record = lambda row, n=n: rec[n].append(row.copy())
    bus.attach({n: lp.inbox for n, lp in loops.items()})
    Ts_ns = seconds_to_ns(cfg.timing.Ts)
    for lp in loops.values():
        lp.enable()
    k = 0
    stop_k = int(round(stop_at_s / cfg.timing.Ts))
    while True:
        if k == stop_k:
            for lp in loops.values():
                lp.begin_stop("test stop")
        if k > stop_k and not any(lp.ramping for lp in loops.values()):
            break
        for lp in loops.values():
            lp.step(k * Ts_ns)
        bus.flush()
        k += 1
    for lp in loops.values():
        lp.disable()
    return {n: np.array(r) for n, r in rec.items()}, loops, stop_k


def cmd_norm(lp, rows, node):
    return np.linalg.norm(rows[:, lp.layout.index[CMD[node]]], axis=1)


@pytest.mark.parametrize("over", [[], ["safety.stop_ramp=0.2", "output.decimate=3"], ["safety.stop_ramp=0"],
                                  ["scheme=direct"], ["scheme=wave"], ["scheme=tdpa"]],
                         ids=["default", "0.2s-decimated", "zero", "direct", "wave", "tdpa"])
def test_stop_ramps_every_command_to_zero(over):
    cfg = load_config(SMOKE, over)
    rows, loops, stop_k = drive(cfg, 2.0)
    s = cfg.safety
    n_ramp = max(1, int(round(s.stop_ramp / cfg.timing.Ts)))
    for n, lp in loops.items():
        r = rows[n]
        lay = lp.layout
        eng, safe = r[:, lay["engage"]], r[:, lay["safe"]]
        u = cmd_norm(lp, r, n)
        assert lp.k == stop_k + n_ramp                   # exactly stop_ramp more ticks
        assert u[-1] == 0.0 and eng[-1] == 0.0 and safe[-1] == 1.0     # the last row: at rest, zero command
        t = r[:, lay["t"]]
        ramp = t >= stop_k * cfg.timing.Ts - 1e-12
        before = ~ramp
        assert eng[before][-1] == 1.0 and u[before][-1] > 0.0            # it was running the law
        # the ramp: safe throughout, g never rises, |command| within the fading envelope
        assert (safe[ramp] == 1.0).all() and np.all(np.diff(eng[ramp]) <= 0)
        j = np.round((t[ramp] - stop_k * cfg.timing.Ts) / cfg.timing.Ts).astype(int) + 1
        fade = 1.0 - j / n_ramp
        assert np.all(eng[ramp] <= fade + 1e-12)
        peak = np.max(u[before][-20:]) * 5 + 1e-9       # the safe behaviour's command, bounded
        assert np.all(u[ramp] <= fade * peak + 1e-12)
        # the device got the disable: zero command, later commands refused
        dev = lp.device
        assert not dev.enabled and np.all(dev.cmd == 0.0)
        dev.command_force(np.ones(2)) if n != "slave" else dev.command_torque(np.ones(2))
        assert np.all(dev.cmd == 0.0) and dev.refused == 1
    m1 = loops["m1"]
    print(f"{over}: m1 |F_cmd| over the ramp {np.round(cmd_norm(m1, rows['m1'], 'm1')[-n_ramp - 1:], 4)}")


def test_no_stop_no_change():
    """Without a stop, fade stays 1 and the node's numbers are those of the paper's law
    (tests/test_golden.py checks every column; here: the guard never scales anything)."""
    cfg = load_config(SMOKE, ["timing.duration=1"])
    bus = MemoryBus()
    loops = build_loops(cfg, bus.publish)
    bus.attach({n: lp.inbox for n, lp in loops.items()})
    for k in range(101):
        for lp in loops.values():
            lp.step(k * seconds_to_ns(cfg.timing.Ts))
        bus.flush()
    assert all(lp.guard.fade == 1.0 and lp.guard.stopping is None and not lp.ramping for lp in loops.values())
