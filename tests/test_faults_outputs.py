"""Issue 12, sections 2, 3 and 6, with real processes: a full disk, a dead launcher, a closed
log pipe, a node that fails before it is done, and a node's memory for a long run."""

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
from fs_helpers import tiny_tmpfs
from mp_helpers import SMOKE, nodes, transport_overrides
from test_faults_processes import Launch, gone, stats

pytestmark = pytest.mark.multiprocess
DETECT_S = 0.3          # as for a killed peer (test_faults_processes.py); ~16 ms measured
RUN = ["timing.duration=8", "output.figures=false", "limits.warmup=0.3"]
CMD = {"m1": ("F_cmd_x", "F_cmd_y"), "m2": ("F_cmd_x", "F_cmd_y"), "slave": ("tau_1", "tau_2")}


def rows_are_whole_and_contiguous(out: Path, node: str) -> dict:
    """The CSV ends with a whole row and its times increase; the callers compare its row count
    with the node's own count (ticks, or rows written), so no row is missing inside it."""
    p = out / f"{node}.csv"
    assert p.read_bytes().endswith(b"\n"), f"{node}: a torn last row"
    d = read_timeseries(p)
    assert len(d["t"]) > 0 and np.all(np.diff(d["t"]) > 0)
    return d


def ramped_out(d: dict, node: str) -> bool:
    a, b = CMD[node]
    return d["engage"][-1] == 0.0 and d[a][-1] == 0.0 and d[b][-1] == 0.0


# ------------------------------------------------------------------ section 2: a full disk
@pytest.mark.timeout(120)
def test_full_disk_stops_the_run_cleanly(tmp_path):
    """`dualtele launch` into a 1 MiB tmpfs (the smoke run needs ~1.3 MB): the first node whose
    CSV write fails goes safe, stops the run and says "disk full writing <file>" (exit 7); the
    others see a clean stop (exit 4), or meet the full disk themselves (7). Every CSV ends with
    a whole row and holds its rows without holes (as many as its stats say), every node wrote
    its stats (the space it held back), and the launcher's report is written or says why not."""
    with tiny_tmpfs(tmp_path / "disk", 1024) as disk:
        out = disk / "run"
        la = Launch(out, transport_overrides("full") + ["output.figures=true"])
        try:
            text = la.finish(timeout=90)
        finally:
            la.cleanup()
        assert la.p.returncode == 1, text
        assert "Traceback" not in text
        codes = {n: stats(out, n)["exit"]["code"] for n in ("m1", "m2", "slave")}
        assert set(codes.values()) <= {4, 7} and 7 in codes.values(), codes
        for n, c in codes.items():
            s = stats(out, n)
            if c == 7:
                assert f"disk full writing {out / n}.csv" in s["exit"]["message"]
                assert f"{CLI_OF[n]:>7}: exit 7" in text
            else:
                assert "asked to stop" in s["exit"]["message"] and "disk full writing" in s["exit"]["message"]
            assert s["ticks"] < s["ticks_planned"]
            d = rows_are_whole_and_contiguous(out, n)
            assert len(d["t"]) == s["record"]["rows_written"]
            if c == 4:
                assert ramped_out(d, n)             # it could still record its ramp
        assert (out / "metrics.json").is_file() or "no report" in text, text
        if (out / "metrics.json").is_file():
            m = json.loads((out / "metrics.json").read_text())
            assert m["runner"]["complete"] is False
        print(f"full disk: exit codes {codes}; rows kept "
              f"{ {n: stats(out, n)['record']['rows_written'] for n in codes} }")


# ------------------------------------------------------------------ section 3: the launcher dies
@pytest.mark.timeout(90)
def test_nodes_stop_cleanly_when_the_launcher_is_killed(tmp_path):
    """SIGKILL of `dualtele launch` mid-run: each node notices at once (a pidfd of the
    launcher), ramps out, writes its outputs and exits 8; nobody dies on the broken pipe."""
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("klaunch") + RUN)
    try:
        pids = la.running(100)
        t_kill = time.monotonic_ns()
        os.kill(la.p.pid, signal.SIGKILL)
        la.p.stdout.close()                     # the launcher's pipes are gone with it
        la.p.wait()
        took = gone(list(pids.values()), 10)
    finally:
        la.cleanup()
    assert took is not None and took < 1.0, took
    # the launcher's space reserve (and the nodes') died with them: nothing named is left (issue 18, item 6)
    assert not [p.name for p in out.iterdir() if p.name.endswith(".reserve")]
    for n in ("m1", "m2", "slave"):
        s = stats(out, n)
        assert s["exit"]["code"] == 8 and "the launcher" in s["exit"]["message"], s["exit"]
        t_kill_s = (t_kill - s["start"]["epoch_mono_ns"]) / 1e9
        went = next(e for e in s["safety"]["events"] if e.get("safe") and "stopping" in e["why"])
        detect = went["t_s"] - t_kill_s
        assert -0.002 <= detect < DETECT_S, f"{n} noticed the launcher's death after {detect * 1e3:.0f} ms"
        d = rows_are_whole_and_contiguous(out, n)
        assert len(d["t"]) == s["ticks"] and ramped_out(d, n)
        log = (out / f"{n}.log").read_text()
        assert "the launcher" in log and "died" in log           # the log in the run folder has it all
        print(f"launcher killed: {n} noticed after {detect * 1e3:.1f} ms; all gone after {took * 1e3:.0f} ms")


@pytest.mark.timeout(90)
def test_a_closed_log_pipe_does_not_kill_the_node(tmp_path):
    """master 2's log goes through `head -n 3`, which exits after three lines: its pipe is
    closed from then on. It runs to the end as if nothing happened (exit 0, every tick), its
    log file has every line and says when the pipe went, and its peers never lose it."""
    out = tmp_path / "run"
    head = ["sh", "-c", '"$@" 2>&1 | head -n 3', "sh"]
    with nodes(out, transport_overrides("pipe") + ["timing.duration=7", "output.figures=false"],
               wrap={"m2": head}) as la:
        la.start_all()
        codes = la.wait(timeout=60)
    assert codes == {"slave": 0, "m1": 0, "m2": 0}, codes
    for n in ("m1", "m2", "slave"):
        s = stats(out, n)
        assert s["exit"]["code"] == 0 and s["ticks"] + s["ticks_skipped"] == s["ticks_planned"], (n, s["exit"])
        assert all(e.get("to") != "lost" for e in s["safety"]["events"]), s["safety"]["events"]
    log = (out / "m2.log").read_text()
    assert "m2: t = 5.0 s" in log and "m2: finished at t = 7.0" in log
    assert "stderr: Broken pipe" in log and "the log goes on in this file only" in log
    assert len(la.lines["m2"]) == 3                               # what got through the pipe


FAULT = """\
import dualtele.runtime.loop as loop
_step = loop.NodeLoop.step
def step(self, *a, **kw):
    if self.k == 150:
        raise RuntimeError("injected fault at tick 150")
    return _step(self, *a, **kw)
loop.NodeLoop.step = step
"""


@pytest.mark.timeout(90)
def test_a_node_that_fails_is_never_done(tmp_path):
    """master 2 fails inside its loop (a fault injected at tick 150): its peers must see it
    lost (the liveliness token goes without a "done"), hold safe and stop with exit 6, not
    sit in safe mode until the end; its traceback is in its log file."""
    inject = tmp_path / "inject"
    inject.mkdir()
    (inject / "sitecustomize.py").write_text(FAULT)
    out = tmp_path / "run"
    path = os.pathsep.join([str(inject)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))
    with nodes(out, transport_overrides("fail") + RUN, wrap={"m2": ["env", f"PYTHONPATH={path}"]}) as la:
        la.start_all()
        codes = la.wait(timeout=60)
    assert codes["m2"] == 1, codes
    assert codes["m1"] == 6 and codes["slave"] == 6, codes
    for n in ("m1", "slave"):
        s = stats(out, n)
        assert "lost peer m2" in s["exit"]["message"]
        assert s["t_end_s"] < 3.0                   # stopped soon after, not at the end (8 s)
    assert "injected fault at tick 150" in (out / "m2.log").read_text()
    d = rows_are_whole_and_contiguous(out, "m2")               # its rows up to the fault are on disk
    assert len(d["t"]) == 150                                    # ticks 0-149, whole


# ------------------------------------------------------------------ section 6: memory
def memory_mb(pid: int) -> dict:
    """VmRSS (everything resident, shared library pages included) and RssAnon (this
    process's private memory) [MB]."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "RssAnon:")):
            out[line.split(":")[0]] = int(line.split()[1]) / 1024
    return out


@pytest.mark.timeout(60)
def test_a_long_run_needs_no_more_memory_than_a_short_one(tmp_path):
    """A node of a 2 h run at 1 kHz, waiting for its peers with everything built (recorder,
    devices, loop): the memory of the 4 s smoke node (within 15 MB), under 150 MB private.
    The old recorder preallocated the run before the start (7.2 M rows x 48 x 8 B = 2.8 GB).
    Most of a node's resident set (~250 MB) is library code and data (numba's LLVM, Pinocchio,
    pyarrow, numpy, scipy, Zenoh), the same for any run; docs/benchmarks.md has the figures."""
    sizes = {}
    for tag, over in (("short", []), ("long", ["timing.Ts=0.001", "timing.duration=7200"])):
        out = tmp_path / tag
        args = ["node", "master1", str(SMOKE), "--out", str(out)]
        for o in transport_overrides(f"mem{tag}", **{"transport.start_timeout": 20}) + over:
            args += ["--set", o]
        p = subprocess.Popen([*cli_command(sys.executable), *args], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            for line in p.stdout:
                if "waiting for" in line and "session" in line:
                    break
            time.sleep(0.5)
            sizes[tag] = memory_mb(p.pid)
        finally:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate(timeout=10)
    print(f"node memory waiting for its peers: 4 s at 100 Hz {sizes['short']}, 2 h at 1 kHz {sizes['long']} (MB)")
    assert sizes["long"]["VmRSS"] < sizes["short"]["VmRSS"] + 15.0, sizes
    assert sizes["long"]["RssAnon"] < 150.0, sizes
