"""Issue 18, items 1, 4, 6 (the report's space reserve), 11 and 13: the run folder's
lifecycle with real processes and real files. `--overwrite` never loses the earlier run before
the new one has started; a start that fails leaves nothing that blocks a retry; a run whose
nodes did not all finish is still reported, marked incomplete; a full disk and a Ctrl-C during
the first compile end in one line and their exit status."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dualtele.config import load_config
from dualtele.io.rundir import BACKUP, PreviousRun, SpaceReserve, check_run_dir, holds_run, recover
from dualtele.runtime.launcher import cli_command
from fs_helpers import tiny_tmpfs
from mp_helpers import SMOKE, reaped, run_cli, transport_overrides
from test_faults_processes import Launch, gone

SHORT = ["timing.duration=2", "limits.warmup=0.3"]
# a start that cannot happen: the slave cannot listen on an address of no local interface, so
# it fails and the masters give up after start_timeout (exit 3); no timing involved
NO_START = ["transport.listen.slave=[tcp/192.0.2.1:7000]", "transport.start_timeout=3"]


def digest(out: Path) -> dict[str, str]:
    """Every file of the run folder (hidden ones aside) and its content's hash."""
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*")) if p.is_file() and not p.name.startswith(".")}


def launch(out: Path, overrides, *extra: str, timeout: float = 120) -> subprocess.CompletedProcess:
    args = ["launch", SMOKE, "--out", out, *extra]
    for o in overrides:
        args += ["--set", o]
    return run_cli(args, timeout=timeout)


# ------------------------------------------------------------------ item 1: --overwrite
@pytest.mark.multiprocess
@pytest.mark.timeout(300)
def test_overwrite_keeps_the_earlier_run_until_the_new_one_starts(tmp_path):
    """A finished launch; `launch --overwrite` whose nodes cannot start leaves it exactly as
    it was (every file, byte for byte, nothing set aside left over); a `launch --overwrite`
    that starts replaces it (the nodes used to refuse the earlier m2.stats.json after the
    launcher had already deleted the CSVs, metrics and figures)."""
    out = tmp_path / "run"
    r = launch(out, transport_overrides("ow1") + SHORT)
    assert r.returncode == 0, r.stdout
    before = digest(out)
    assert {"metrics.json", "m2.stats.json", "m1.csv", "figures/teleoperation.png"} <= set(before)

    r = launch(out, transport_overrides("ow2") + SHORT + NO_START, "--overwrite")
    assert r.returncode == 1, r.stdout
    assert "the run did not start" in r.stdout and "holds the earlier run again" in r.stdout, r.stdout
    assert digest(out) == before
    assert not (out / BACKUP).exists()

    r = launch(out, transport_overrides("ow3") + SHORT, "--overwrite")
    assert r.returncode == 0, r.stdout
    assert "already holds" not in r.stdout and "no report" not in r.stdout, r.stdout
    after = digest(out)
    assert set(after) >= set(before) and after["m1.csv"] != before["m1.csv"]
    sessions = {json.loads((out / f"{n}.stats.json").read_text())["session_id"] for n in ("m1", "m2", "slave")}
    assert len(sessions) == 1 and sessions.pop().startswith("t-ow3-")
    assert not (out / BACKUP).exists()


@pytest.mark.multiprocess
@pytest.mark.timeout(200)
def test_a_launcher_killed_while_it_overwrites_loses_nothing(tmp_path):
    """SIGKILL of `launch --overwrite` while its nodes wait for each other: the earlier run is
    still set aside in the folder (the launcher died with it). The next command there (here
    `report`) sees that its owner is gone and the new run never started, and puts it back."""
    out = tmp_path / "run"
    r = launch(out, transport_overrides("kl1") + SHORT + ["output.figures=false"])
    assert r.returncode == 0, r.stdout
    before = digest(out)
    la = Launch(out, transport_overrides("kl2") + SHORT + ["transport.listen.slave=[tcp/192.0.2.1:7000]",
                                                          "transport.start_timeout=60"], extra=["--overwrite"])
    try:
        waiting = set()
        for line in la.p.stdout:                 # both masters wait for the slave (bounded by the timeout)
            waiting |= {n for n in ("m1", "m2") if f"{n}: waiting for slave" in line}
            if waiting == {"m1", "m2"}:
                break
        assert (out / BACKUP).is_dir()
        pids = list(la.node_pids().values())
        os.kill(la.p.pid, signal.SIGKILL)
        la.p.wait(timeout=10)
        assert gone(pids, 30) is not None          # the nodes notice and leave (exit 8)
    finally:
        la.cleanup()
    assert (out / BACKUP).is_dir() and not (out / "metrics.json").exists()
    r = run_cli(["report", out], timeout=60)
    assert r.returncode == 0, r.stdout
    assert "restored the earlier run" in r.stdout, r.stdout
    assert not (out / BACKUP).exists()
    assert {k: v for k, v in digest(out).items() if k != "metrics.json"} == \
           {k: v for k, v in before.items() if k != "metrics.json"}


def test_a_set_aside_in_use_is_left_alone(tmp_path):
    """While its owner lives (holds the lock), `recover` never touches a set-aside run."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("name: x\n")
    (out / "m1.csv").write_text("t\n0\n")
    prev = PreviousRun.set_aside(out)
    assert prev is not None and not holds_run(out)
    assert recover(out) is None and (out / BACKUP / "m1.csv").is_file()
    prev.restore()
    assert (out / "m1.csv").read_text() == "t\n0\n" and not (out / BACKUP).exists()


def test_stats_alone_mark_a_run(tmp_path):
    """A folder holding only a node's stats holds a run (they used to be overlooked)."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "m2.stats.json").write_text("{}")
    with pytest.raises(Exception, match="already holds a run"):
        check_run_dir(out)


# ------------------------------------------------------------------ item 4: incomplete runs
@pytest.mark.multiprocess
@pytest.mark.timeout(150)
def test_sigkill_of_one_node_still_gives_a_report(tmp_path):
    """SIGKILL of master 2 mid-run: `launch` writes metrics.json over what was recorded, with
    `runner.complete: false` and `runner.missing: [m2.stats.json]`, and says INCOMPLETE."""
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("kill1") + ["timing.duration=6", "limits.warmup=0.3", "output.figures=false"])
    try:
        pids = la.running(100)
        os.kill(pids["m2"], signal.SIGKILL)
        text = la.finish(timeout=90)
    finally:
        la.cleanup()
    assert la.p.returncode == 1, text
    assert "killed by SIGKILL" in text and "INCOMPLETE (no m2.stats.json)" in text, text
    m = json.loads((out / "metrics.json").read_text())
    assert m["runner"]["complete"] is False and m["runner"]["missing"] == ["m2.stats.json"]
    assert set(m["runner"]["nodes"]) == {"m1", "slave"}
    assert m["objectives"]["x_s"]["nrmse"] is not None
    assert set(json.loads((out / "columns.json").read_text())) == {"m1", "m2", "slave"}


def test_report_on_an_interrupted_lockstep_run(tmp_path):
    """A lock-step run stopped by Ctrl-C (a KeyboardInterrupt at t = 1 s, raised where the
    runner's loop would meet it) keeps its CSVs and writes no metrics.json; `dualtele report`
    then gives metrics over the rows recorded, marked incomplete (it used to refuse: no stats)."""
    from dualtele.runtime.lockstep import RunInterrupted, run
    from dualtele.runtime.report import report, summary
    cfg = load_config(SMOKE, ["output.figures=false"])
    out = tmp_path / "run"

    def ctrl_c_at_1s(sender, t_ns, payload):
        if t_ns >= 1_000_000_000:
            raise KeyboardInterrupt
        return payload
    with pytest.raises(RunInterrupted):
        run(cfg, out_dir=out, tamper=ctrl_c_at_1s)
    assert not (out / "metrics.json").exists()
    m = report(out)
    assert json.loads((out / "metrics.json").read_text())["runner"]["complete"] is False
    assert m["runner"]["kind"] == "lockstep" and m["runner"]["rows_planned"] == cfg.timing.n_ticks + 1
    assert all(r == 100 for r in m["runner"]["rows"].values()), m["runner"]["rows"]   # t = 0 .. 0.99 s
    assert m["duration_s"] == pytest.approx(0.99)
    assert m["config_hash"] == cfg.hash()
    assert summary(m).startswith("INCOMPLETE (stopped at t = 0.990 s)")


# ------------------------------------------------------------------ item 11: a full disk
@pytest.mark.parametrize("free_kb", [0, 8])
def test_run_on_a_full_disk(tmp_path, free_kb):
    """`dualtele run` into a filesystem that is full (or has room for config.yaml only): one
    line naming the file, exit 7, no traceback, and no file of the run left (none torn)."""
    with tiny_tmpfs(tmp_path / "disk", 256) as disk:
        fd = os.open(disk / "fill", os.O_WRONLY | os.O_CREAT, 0o600)
        try:
            while os.write(fd, bytes(4096)):
                pass
        except OSError:
            pass
        finally:
            os.close(fd)
        st = os.statvfs(disk)
        if free_kb:
            os.truncate(disk / "fill", os.path.getsize(disk / "fill") - free_kb * 1024)
        assert st.f_bavail == 0
        out = disk / "run"
        r = run_cli(["run", SMOKE, "--out", out, "--no-progress", "--set", "output.figures=false"], timeout=120)
        assert r.returncode == 7, r.stdout
        assert "Traceback" not in r.stdout and "Errno" not in r.stdout, r.stdout
        lines = [s for s in r.stdout.splitlines() if s.strip()]
        assert len(lines) == 1 and lines[0].startswith("dualtele run: disk full writing "), r.stdout
        assert "nothing was run" in lines[0]
        assert not out.exists() or sorted(p.name for p in out.iterdir()) == [], list(out.iterdir())


# ------------------------------------------------------------------ item 13: interrupted starts
@pytest.mark.timeout(240)
def test_ctrl_c_during_the_first_compile(tmp_path):
    """An empty kernel cache, so the compile is real; SIGINT once numba has written its first
    cache file (the compile is under way, most kernels still to do): one line, exit 130 (not
    click's `Aborted!` and 1, nor a Ctrl-C swallowed by numba), and nothing in --out."""
    cache = tmp_path / "cache"
    out = tmp_path / "run"
    with reaped(subprocess.Popen([*cli_command(sys.executable), "run", str(SMOKE), "--out", str(out), "--no-progress"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                 env={**os.environ, "DUALTELE_CACHE_DIR": str(cache), "PYTHONUNBUFFERED": "1"})) as p:
        t_end = time.monotonic() + 180
        while not any(cache.rglob("*.nbi")):
            assert p.poll() is None and time.monotonic() < t_end, "no compile seen"
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        text, _ = p.communicate(timeout=60)
    assert p.returncode == 130, text
    assert "Aborted" not in text and "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "SIGINT before the start; nothing was run" in text
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())
    check_run_dir(out)                       # a retry is not refused


@pytest.mark.multiprocess
@pytest.mark.timeout(120)
def test_a_node_that_never_starts_leaves_nothing_that_blocks_a_retry(tmp_path):
    """A node alone times out (exit 3), and again (not `already holds m1.csv`: exit 2); a third
    attempt stopped by SIGINT while it waits ends 130. The folder holds only its log."""
    out = tmp_path / "run"
    base = ["node", "master1", SMOKE, "--out", out]
    for o in transport_overrides("alone") + ["transport.start_timeout=1"]:
        base += ["--set", o]
    for attempt in (1, 2):
        r = run_cli(base, timeout=60)
        assert r.returncode == 3, (attempt, r.stdout)
        assert sorted(p.name for p in out.iterdir()) == ["m1.log"], list(out.iterdir())
    with reaped(subprocess.Popen([*cli_command(sys.executable), *map(str, base[:-1]), "transport.start_timeout=60"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)) as p:
        seen = []
        for line in p.stdout:                    # this attempt's own log (bounded by the test's timeout)
            seen.append(line)
            if "waiting for" in line:
                break
        p.send_signal(signal.SIGINT)
        text, _ = p.communicate(timeout=30)
        text = "".join(seen) + text
    assert p.returncode == 130, text
    assert sorted(p.name for p in out.iterdir()) == ["m1.log"]
    check_run_dir(out)


# ------------------------------------------------------------------ item 6: the space reserve
def test_the_space_reserve_has_no_name_and_dies_with_its_holder(tmp_path):
    """The reserve holds its space (the filesystem's free space drops by it) without a name in
    the folder, and a holder killed by SIGKILL gives it back (a named `.launch.reserve` used to
    stay in the run folder for good)."""
    nbytes = 256 * 1024
    with tiny_tmpfs(tmp_path / "disk", 1024) as disk:
        def free() -> int:
            st = os.statvfs(disk)
            return st.f_bavail * st.f_frsize
        before = free()
        code = ("import sys, time; from pathlib import Path; from dualtele.io.rundir import SpaceReserve; "
                f"r = SpaceReserve(Path({str(disk)!r}) / '.launch.reserve', {nbytes}); "
                "print(r.held, flush=True); time.sleep(60)")
        p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        try:
            assert p.stdout.readline().strip() == "True"
            assert before - free() >= nbytes
            assert list(disk.iterdir()) == []
            p.kill()
            p.wait(timeout=10)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        assert free() == before and list(disk.iterdir()) == []
        r = SpaceReserve(disk / ".launch.reserve", nbytes)      # and in this process: release gives it back
        assert r.held and before - free() >= nbytes
        r.release()
        assert free() == before


def test_two_overwrites_at_once_are_refused(tmp_path):
    """A second --overwrite while the first still holds the earlier run aside: one message."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "m1.csv").write_text("t\n0\n")
    prev = PreviousRun.set_aside(out)
    try:
        (out / "m1.csv").write_text("t\n")        # the first one's new run
        with pytest.raises(Exception, match="another command is replacing the run"):
            PreviousRun.set_aside(out)
    finally:
        prev.restore()
    assert (out / "m1.csv").read_text() == "t\n0\n"
