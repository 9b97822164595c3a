"""Stopping and dying, with real processes over Zenoh: Ctrl-C / SIGTERM to a node or to the
launcher stops all three within 1 s with complete outputs; SIGKILL of one node makes the other
two go safe, write their outputs and exit 6 naming the lost peer, and `dualtele launch` says
which node died and how; SIGSTOP of one node (frozen, its Zenoh links kept) makes the others go
stale and resume. Every test is bounded and reaps its process groups.

Tolerances (loaded 2-core host, 10-50 ms stalls):
- STOP_S = 1.0 s is the requirement itself; a node needs ~0.1-0.3 s (end of tick, last CSV
  chunk, stats, Zenoh close, interpreter exit), so the margin covers several stalls.
- DETECT_S = 0.3 s for SIGKILL detection: the liveliness DELETE arrived 17-125 ms after the
  kill in 9 measured trials, and whatever it does the arrival-gap watchdog fires at
  safety.stale_gap (0.2 s) + one tick (10 ms); the rest is stall margin.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dualtele.io.timeseries import read_timeseries
from dualtele.runtime.launcher import CLI_OF, cli_command
from mp_helpers import SMOKE, nodes, transport_overrides

pytestmark = pytest.mark.multiprocess
STOP_S = 1.0
DETECT_S = 0.3
RUN = ["timing.duration=8", "output.figures=false", "limits.warmup=0.3"]


def csv_rows(p: Path) -> int:
    try:
        with open(p, "rb") as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except OSError:
        return 0


def wait_rows(out: Path, n: int, timeout: float, procs=()) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(csv_rows(out / f"{x}.csv") >= n for x in ("m1", "m2", "slave")):
            return
        if any(p.poll() is not None for p in procs):
            break
        time.sleep(0.05)
    raise AssertionError(f"the run did not reach {n} rows in {timeout} s")


def stats(out: Path, n: str) -> dict:
    return json.loads((out / f"{n}.stats.json").read_text())


def children(pid: int) -> dict[int, str]:
    """pid -> command line of the direct children of pid."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            pass
    return out


def gone(pids, timeout: float) -> float | None:
    """Seconds until every pid has exited (zombies count as exited), None after timeout."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        alive = []
        for p in pids:
            try:
                st = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
                if st != "Z":
                    alive.append(p)
            except OSError:
                pass
        if not alive:
            return time.monotonic() - t0
        time.sleep(0.005)
    return None


class Launch:
    """`dualtele launch` as a real process in its own group; killed with its nodes at exit."""

    def __init__(self, out: Path, overrides, extra=()):
        args = ["launch", str(SMOKE), "--out", str(out), *extra]
        for o in overrides:
            args += ["--set", o]
        self.p = subprocess.Popen([*cli_command(sys.executable), *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.nodes: dict[int, str] = {}
        self.out = out

    def running(self, rows: int) -> dict[str, int]:
        """Wait until every node has recorded `rows` rows; the three nodes' pids."""
        wait_rows(self.out, rows, 60, [self.p])
        pids = self.node_pids()
        assert len(pids) == 3, pids
        return pids

    def node_pids(self) -> dict[str, int]:
        self.nodes.update(children(self.p.pid))
        return {n: pid for n in ("m1", "m2", "slave") for pid, cmd in self.nodes.items() if f" {CLI_OF[n]} " in cmd}

    def finish(self, timeout: float) -> str:
        out, _ = self.p.communicate(timeout=timeout)
        return out

    def cleanup(self) -> None:
        pids = list(self.nodes)
        for pid in [self.p.pid, *pids]:
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.p.communicate(timeout=10)
        except Exception:
            pass


def check_outputs(out: Path, node: str, t_stop: float | None = None) -> dict:
    """The node's CSV parses, its rows are complete up to its end, its stats are there."""
    s = stats(out, node)
    d = read_timeseries(out / f"{node}.csv")
    assert len(d["t"]) == s["ticks"] // 1, (node, len(d["t"]), s["ticks"])     # every tick recorded
    assert np.all(np.diff(d["t"]) > 0)
    assert d["t"][-1] == pytest.approx(s["t_end_s"], abs=1e-6)
    if t_stop is not None:
        assert d["t"][-1] >= t_stop - 0.05
    return d


# ------------------------------------------------------------------ Ctrl-C / SIGTERM
@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_to_one_node_stops_all_within_1s(tmp_path, sig):
    out = tmp_path / "run"
    with nodes(out, transport_overrides("sig") + RUN) as la:
        la.extra_args = ["--rerun", "save"]
        la.start_all()
        wait_rows(out, 150, 60, la.procs.values())
        os.killpg(la.procs["m1"].pid, sig)
        took = gone([p.pid for p in la.procs.values()], 10)
        codes = la.wait(timeout=5)
    assert took is not None and took < STOP_S, f"stopping took {took} s"
    assert codes == {"slave": 4, "m1": 128 + sig, "m2": 4}, codes
    for n in ("m1", "m2", "slave"):
        check_outputs(out, n)
        assert stats(out, n)["ticks"] < stats(out, n)["ticks_planned"]
    assert "stopped by SIG" in stats(out, "m1")["exit"]["message"]
    # the Rerun recordings of a stopped run are complete files
    from rerun.chunk import RrdReader
    for n in ("m1", "m2", "slave"):
        rows = sum(ch.num_rows for ch in RrdReader(out / f"{n}.rrd").stream())
        assert rows > 0, n
    # the merged report of a stopped run says it is incomplete
    from dualtele.runtime.report import report
    m = report(out)
    assert m["runner"]["complete"] is False
    print(f"stop after {sig.name} to m1: {took * 1e3:.0f} ms")


@pytest.mark.timeout(90)
def test_sigterm_to_launcher_stops_all_within_1s(tmp_path):
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("lterm") + RUN)
    try:
        pids = la.running(150)
        os.kill(la.p.pid, signal.SIGTERM)
        took = gone(list(pids.values()), 10)
        text = la.finish(timeout=30)
    finally:
        la.cleanup()
    assert took is not None and took < STOP_S, f"nodes stopped {took} s after SIGTERM to the launcher"
    assert la.p.returncode == 128 + signal.SIGTERM, text
    assert "Traceback" not in text
    for n in ("m1", "m2", "slave"):
        check_outputs(out, n)
        assert f"{CLI_OF[n]:>7}: exit" in text
    print(f"nodes stopped {took * 1e3:.0f} ms after SIGTERM to the launcher")


# ------------------------------------------------------------------ SIGKILL
@pytest.mark.timeout(90)
@pytest.mark.parametrize("victim", ["m2", "slave"])
def test_sigkill_of_one_node(tmp_path, victim):
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("kill") + RUN)
    try:
        wait_rows(out, 150, 60, [la.p])
        pids = la.node_pids()
        t_kill = time.monotonic_ns()
        os.kill(pids[victim], signal.SIGKILL)
        text = la.finish(timeout=30)
    finally:
        la.cleanup()
    assert la.p.returncode == 1, text
    assert f"{CLI_OF[victim]:>7}: killed by SIGKILL" in text, text
    survivors = [n for n in ("m1", "m2", "slave") if n != victim]
    for n in survivors:
        s = stats(out, n)
        assert f"{CLI_OF[n]:>7}: exit 6: lost a peer" in text
        assert s["exit"]["code"] == 6 and f"lost peer {victim}" in s["exit"]["message"]
        t_kill_s = (t_kill - s["start"]["epoch_mono_ns"]) / 1e9
        # a host stall before the kill may already have caused a stale episode (it resumed):
        # judge the events from the kill on (2 ms: the tick and clock-read granularity)
        after = [e for e in s["safety"]["events"] if e["t_s"] >= t_kill_s - 0.002]
        # the first sign is the liveliness DELETE (lost) or, if that is slower than
        # safety.stale_gap, the arrival gap (stale); the token's loss must come in the end
        first = next(e for e in after if e.get("peer") == victim)
        assert first["to"] in ("lost", "stale")
        lost_at = next(e["t_s"] for e in after if e.get("peer") == victim and e["to"] == "lost")
        detect = first["t_s"] - t_kill_s
        assert -0.002 <= detect < DETECT_S, f"{n} saw {victim} go {detect * 1e3:.0f} ms after the kill"
        d = check_outputs(out, n)
        # from the detection on it stayed safe (recorded) for lost_hold, then stopped
        safe = d["safe"] > 0.5
        assert safe[d["t"] >= first["t_s"]].all()
        # held for safety.lost_hold (0.3 s) before stopping: never less than that (one tick of
        # slack), and late by at most a host stall or two (0.36 s was seen under load)
        held = d["t"][-1] - lost_at
        assert 0.3 - 0.002 <= held < 0.3 + 0.25, held
        assert d["engage"][-1] == 0.0
        print(f"SIGKILL {victim}: {n} safe after {detect * 1e3:.1f} ms ({first['to']})")


# ------------------------------------------------------------------ SIGSTOP (a frozen peer)
FREEZE_S = 0.5     # over safety.stale_gap (0.2 s), under the Zenoh link lease (1 s)
STALE_GAP = 0.2


@pytest.mark.timeout(90)
def test_frozen_peer_goes_stale_and_the_run_resumes(tmp_path):
    """SIGSTOP m2 for 0.5 s, then SIGCONT: a frozen process keeps its Zenoh links and token, so
    only the arrival gap can tell. The slave and m1 go safe stale_gap after m2's last message,
    come back once fresh data is released again, and the run ends normally (on_stale: resume)."""
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("freeze") + RUN)
    try:
        wait_rows(out, 150, 60, [la.p])
        pid = la.node_pids()["m2"]
        os.kill(pid, signal.SIGSTOP)
        time.sleep(FREEZE_S)
        os.kill(pid, signal.SIGCONT)
        text = la.finish(timeout=40)
    finally:
        la.cleanup()
    assert la.p.returncode == 0, text
    m2 = check_outputs(out, "m2")
    s2 = stats(out, "m2")
    # it resynchronised to the clock after the freeze (over timing.resync_after): the missed
    # ticks are skipped and counted, never replayed (tests/test_faults_stalls.py)
    assert s2["ticks"] + s2["ticks_skipped"] == s2["ticks_planned"] and s2["ticks_skipped"] >= 0.8 * FREEZE_S / 0.01
    # m2's time series has one hole: its last tick before the freeze and its first after
    gaps = np.diff(m2["t"])
    i = int(np.argmax(gaps))
    t_last, t_back = m2["t"][i], m2["t"][i + 1]
    assert FREEZE_S - 0.05 <= t_back - t_last <= FREEZE_S + 0.3, (t_last, t_back)
    delay = {"slave": 0.02, "m1": 0.08}                # smoke.yaml: d2 and d3
    for n in ("slave", "m1"):
        s = stats(out, n)
        assert s["exit"]["code"] == 0 and s["ticks"] + s["ticks_skipped"] == s["ticks_planned"], s["exit"]
        ev = [e for e in s["safety"]["events"] if e.get("peer") == "m2"]
        assert all(e["to"] != "lost" for e in ev), ev           # the token never dropped
        # a host stall elsewhere in the run may have made its own short episode: take the
        # one around the freeze
        went = next(e for e in ev if e["to"] == "stale" and e["t_s"] > t_last)
        back = next(e for e in ev if e["to"] == "ok" and e["t_s"] > went["t_s"])
        # stale: never before stale_gap after m2's last message (arrival >= send), late by at
        # most a tick, the transport and a host stall
        assert STALE_GAP - 0.002 <= went["t_s"] - t_last <= STALE_GAP + 0.15, (n, went, t_last)
        # back: the first fresh message must also come out of the delay line (arrival + d)
        assert delay[n] - 0.002 <= back["t_s"] - t_back <= delay[n] + 0.15, (n, back, t_back)
        d = check_outputs(out, n)
        during = (d["t"] > went["t_s"] + 0.011) & (d["t"] < back["t_s"] - 0.011)
        assert during.any() and (d["safe"][during] > 0.5).all()
        assert d["safe"][-1] == 0.0 and d["engage"][-1] == 1.0      # ramped back in
        print(f"frozen m2: {n} stale {1e3 * (went['t_s'] - t_last):.0f} ms after its last message, "
              f"ok {1e3 * (back['t_s'] - t_back):.0f} ms after its first new one")
