"""Liveness at the start and stalls, with real processes over Zenoh: a channel that never
delivers makes its two ends lose each other (and the third node stop at their request); a node
frozen by SIGSTOP resynchronises to the clock after SIGCONT — it skips the missed ticks (counted)
instead of replaying them in a burst — and a stop that reached it while it was frozen is taken
for the stop it was. Every test is bounded and reaps its process groups.

Tolerances (loaded 2-core host): the tests assert the shape of what was recorded, never wall
times. A freeze of FREEZE_S is at least that long (the test's sleep), longer by the host's
delays in sending the two signals (up to ~0.5 s allowed); the ticks skipped are the freeze
over Ts, less the few ticks the node may have run late before it was stopped.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from dualtele.io.timeseries import read_timeseries
from dualtele.runtime.pacing import resync
from dualtele.runtime.presence import Presence
from dualtele.runtime.tickstats import LoopStats
from mp_helpers import transport_overrides
from test_faults_processes import Launch, stats, wait_rows

TS = 0.01                 # smoke.yaml
RUN = ["output.figures=false", "limits.warmup=0.3"]


MS = 1_000_000


def test_resync_skips_to_the_tick_due_now_only_after_a_stall():
    E, T, after = 10**12, 10 * MS, 50 * MS           # epoch, Ts = 10 ms, resync_after = 50 ms
    assert resync(7, E + 7 * T + 3 * MS, E, T, after) == 7            # on time (3 ms late)
    assert resync(7, E + 7 * T + 50 * MS, E, T, after) == 7           # a short delay is caught up
    assert resync(7, E + 7 * T + 51 * MS, E, T, after) == 12          # 51 ms late: tick 12 is due
    assert resync(7, E + 2_007 * MS, E, T, after) == 200              # a 2 s freeze: ticks 7..199 skipped
    assert resync(7, E + 2_007 * MS, E, T, after, last=100) == 100    # never beyond the run's last tick
    assert resync(7, E + 7 * T + 9 * MS, E, T, 0) == 7                # bound 0: skip only whole periods


def test_loop_stats_count_the_skipped_ticks_and_judge_the_rest_by_their_own_deadlines():
    T = 10 * MS
    st = LoopStats(500, 0, T)
    for k in range(10):
        st.tick(k, k * T + MS, k * T + 2 * MS)
    st.stall(10, 210, 210 * T + 4 * MS)              # tick 10 due at 0.1 s, the loop back at 2.104 s
    for k in range(210, 220):
        st.tick(k, k * T + MS, k * T + 2 * MS)
    tm = st.timing(0.01)
    assert st.ran == 20 and st.skipped == 200 and tm["deadline_misses"] == 0
    assert tm["lateness_s"]["max"] == pytest.approx(1e-3)          # each tick against its own deadline
    assert st.stall_stats() == {"count": 1, "ticks_skipped": 200,
                                "first": [{"t_s": 0.1, "late_s": pytest.approx(2.004), "skipped": 200}]}


def test_presence_waits_for_a_word_after_a_stall_then_names_it():
    p = Presence(["m1", "slave"], grace_s=0.1)
    assert p.newly_lost(1_000 * MS, {"m1"}, set()) == ["slave"]         # no stall: a gone token is lost at once
    q = Presence(["m1", "slave"], grace_s=0.1)
    q.stalled(1_000 * MS, 3_000 * MS)
    assert q.newly_lost(3_001 * MS, set(), set()) == []                 # in the grace: not judged yet
    assert q.newly_lost(3_050 * MS, set(), {"m1"}, ("slave",)) == []    # a finish and a stop request came
    r = Presence(["m1", "slave"], grace_s=0.1)
    r.stalled(1_000 * MS, 3_000 * MS)
    assert r.newly_lost(3_001 * MS, set(), set()) == []
    assert r.newly_lost(3_101 * MS, set(), {"m1"}) == ["slave"]         # no word from the slave: lost
    assert "slave left while this node was stalled (2.000 s from t = 1.000 s)" in r.note()
    assert q.note() == "" and p.note() == ""


@pytest.mark.multiprocess
@pytest.mark.timeout(120)
def test_a_channel_that_never_delivers_loses_the_peer_in_processes(tmp_path):
    """d1 = 10 s (master 1 <-> slave never delivers in the 4 s run), d3 = 1.5 s (master 1 <->
    master 2 delivers late, but within safety.first_message_timeout = 2 s): master 1 and the
    slave lose each other at the bound and exit 6 naming it; master 2 is asked to stop (exit 4);
    nobody calls the 1.5 s channel lost."""
    out = tmp_path / "run"
    la = Launch(out, transport_overrides("silent") + RUN + ["delays.d1=10", "delays.d3=1.5"])
    try:
        text = la.finish(timeout=90)
    finally:
        la.cleanup()
    assert la.p.returncode == 1, text
    assert "STOPPED EARLY" in text and "Traceback" not in text, text
    for n, peer in (("m1", "slave"), ("slave", "m1")):
        s = stats(out, n)
        assert s["exit"]["code"] == 6, s["exit"]
        assert f"lost peer {peer}" in s["exit"]["message"] and "first_message_timeout" in s["exit"]["message"]
        assert s["safety"]["never_heard"] == [peer]
        lost = next(e for e in s["safety"]["events"] if e.get("to") == "lost")
        assert lost["peer"] == peer and 2.0 <= lost["t_s"] < 2.0 + 0.3        # the bound, then a tick or a stall
    s2 = stats(out, "m2")
    assert s2["exit"]["code"] == 4 and "first_message_timeout" in s2["exit"]["message"], s2["exit"]
    assert s2["safety"]["never_heard"] == [] and "lost" not in s2["safety"]["status"].values()
    assert stats(out, "m1")["safety"]["status"]["m2"] != "lost"              # 1.5 s: late, not lost


def _frozen(tmp_path, tag: str, freeze_s: float, at_rows: int, during=None, overrides=()):
    """Launch the smoke run, SIGSTOP master 2 once it has `at_rows` rows, `during(pids)` while
    it is frozen, SIGCONT after freeze_s; the launcher's output and the measured freeze [s]."""
    out = tmp_path / "run"
    la = Launch(out, transport_overrides(tag) + RUN + list(overrides))
    try:
        wait_rows(out, at_rows, 60, [la.p])
        pids = la.node_pids()
        t0 = time.monotonic()
        os.kill(pids["m2"], signal.SIGSTOP)
        if during is not None:
            time.sleep(freeze_s / 2)
            during(pids)
        time.sleep(freeze_s - (time.monotonic() - t0))
        os.kill(pids["m2"], signal.SIGCONT)
        frozen = time.monotonic() - t0
        text = la.finish(timeout=60)
    finally:
        la.cleanup()
    return out, text, frozen


def _check_resynchronised(out, freeze_s: float, frozen: float) -> dict:
    """m2's CSV and stats after a freeze: one gap of about the freeze, no burst after it, the
    skipped ticks counted."""
    d = read_timeseries(out / "m2.csv")
    s = stats(out, "m2")
    t = d["t"]
    dt = np.diff(t)
    i = int(np.argmax(dt))
    assert freeze_s - 0.1 <= dt[i] <= frozen + 0.5, (dt[i], freeze_s, frozen)      # t jumps over the freeze
    # no burst after it: the ticks run in the next 0.2 s are those 0.2 s hold, plus at most the
    # catch-up of a delay under timing.resync_after (0.05 s) — a replay would put ~200 rows there
    back = (t > t[i + 1]) & (t <= t[i + 1] + 0.2)
    assert back.sum() <= (0.2 + 0.05) / TS + 2, t[i:i + 40]
    assert s["ticks"] == len(t)                 # every tick run is recorded
    skipped = s["ticks_skipped"]
    assert (freeze_s - 0.1) / TS <= skipped <= (frozen + 0.5) / TS, (skipped, frozen)
    assert s["ticks"] + skipped <= s["ticks_planned"]
    big = max(s["stalls"]["first"], key=lambda e: e["skipped"])
    assert s["stalls"]["count"] >= 1 and big["skipped"] >= (freeze_s - 0.1) / TS and big["late_s"] >= freeze_s - 0.1
    return s


@pytest.mark.multiprocess
@pytest.mark.timeout(150)
def test_a_frozen_node_resynchronises_instead_of_replaying_its_ticks(tmp_path):
    """SIGSTOP master 2 for 2 s (longer than the Zenoh link lease, 1 s: its peers lose it and
    stop), then SIGCONT: master 2 skips the missed ~200 ticks, says so, finds its peers gone and
    says that this followed its own stall."""
    freeze = 2.0
    out, text, frozen = _frozen(tmp_path, "stall", freeze, 150, overrides=["timing.duration=8"])
    s = _check_resynchronised(out, freeze, frozen)
    log = (out / "m2.log").read_text()
    assert "resynchronised to the clock" in log and "ticks skipped" in log, log
    assert s["exit"]["code"] == 6, s["exit"]
    assert "left while this node was stalled" in s["exit"]["message"], s["exit"]
    assert "ticks skipped, never replayed" in text, text


@pytest.mark.multiprocess
@pytest.mark.timeout(150)
def test_a_stop_that_reached_a_frozen_node_is_taken_for_a_stop(tmp_path):
    """Master 2 is frozen for 0.6 s (under the link lease) and the slave is interrupted (SIGINT)
    meanwhile: the slave's stop request and the peers' tokens going reach master 2 together once
    it runs again. It stops at the slave's request (exit 4) and calls nobody lost."""
    out, text, frozen = _frozen(tmp_path, "stallstop", 0.6, 150, overrides=["timing.duration=8"],
                                during=lambda pids: os.kill(pids["slave"], signal.SIGINT))
    s = stats(out, "m2")
    assert s["exit"]["code"] == 4 and "slave asked to stop" in s["exit"]["message"], s["exit"]
    assert not [e for e in s["safety"]["events"] if e.get("to") == "lost"], s["safety"]["events"]
    d = read_timeseries(out / "m2.csv")
    dt = np.diff(d["t"])
    i = int(np.argmax(dt))
    assert 0.5 <= dt[i] <= frozen + 0.5 and s["ticks_skipped"] >= 0.5 / TS     # the gap stays: no replay
    assert stats(out, "slave")["exit"]["code"] == 130
