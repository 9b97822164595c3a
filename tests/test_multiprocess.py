"""The three-process runtime over real Zenoh: smoke run, start order, missing peer, session
isolation, network namespaces. Every test is bounded in time and reaps what it started.

Timing tolerances are behavioural, with margins for a loaded 2-core host (10-50 ms stalls):
the shim never releases early (exact on one host: send and release stamps come from the
same monotonic clock), and the median extra delay stays within MEDIAN_EXTRA_S. The p99
targets are checked by scripts/bench_realtime.py, not here."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dualtele.io.timeseries import read_timeseries
from mp_helpers import (SMOKE, nodes, read_stats, reaped, require_netns, run_cli, three_namespaces, transport_overrides,
                        undisturbed_run)

pytestmark = pytest.mark.multiprocess

CHANNELS = ("m1->slave", "m2->slave", "slave->m1", "slave->m2", "m1->m2", "m2->m1")
# Median extra delay over the configured one: transport plus one tick's compute is ~1-2 ms on
# an idle host, several ms on a loaded one. 10 ms still tells the smoke config's channels
# apart (20 / 50 / 80 ms): a delay applied on the wrong channel or twice is >= 20 ms off.
MEDIAN_EXTRA_S = 0.010
SHORT = ["timing.duration=1.5", "limits.warmup=0.3", "output.figures=false"]


def check_channels(stats: dict, delays: dict, min_fraction: float = 0.8,
                   median_extra: float = MEDIAN_EXTRA_S) -> None:
    """Messages flowed on all six channels; none reordered or duplicated; delays as configured."""
    sent = {n: stats[n]["bus"]["published"] for n in stats}
    for n, s in stats.items():
        for ch, c in s["channels"].items():
            src = ch.split("->")[0]
            assert c["received"] <= sent[src], f"{ch}: more received than {src} sent (foreign messages?)"
            # the tail still in the delay line (d / Ts ticks) and stall bursts stay well under 20%
            assert c["accepted"] >= min_fraction * sent[src], f"{ch}: {c['accepted']} of {sent[src]} accepted"
            assert c["drops"] == {}, f"{ch}: drops {c['drops']}"
            d = delays[ch]
            assert c["configured_s"] == pytest.approx(d)
            assert c["error"]["n"] == c["accepted"]
            # never early: release = arrival + d >= send + d on one clock
            assert c["delivered"]["n"] > 0
            assert c["error"]["min"] >= -1e-6 and c["delivered_error"]["min"] >= -1e-6
            assert c["error"]["p50"] <= median_extra, f"{ch}: median extra delay {c['error']['p50'] * 1e3:.2f} ms"
    assert {ch for s in stats.values() for ch in s["channels"]} == set(CHANNELS)


SMOKE_DELAYS = {"m1->slave": 0.05, "slave->m1": 0.05, "m2->slave": 0.02, "slave->m2": 0.02,
                "m1->m2": 0.08, "m2->m1": 0.08}


@pytest.mark.timeout(120)
def test_smoke_launch(tmp_path):
    """CI smoke test: `dualtele launch configs/smoke.yaml` end to end."""
    out = tmp_path / "run"
    r = run_cli(["launch", SMOKE, "--out", out, *[a for o in transport_overrides("smoke") for a in ("--set", o)]],
                timeout=100)
    assert r.returncode == 0, r.stdout
    for n in ("master1", "master2", "slave"):
        assert f"{n:>7}: ok" in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["within_limits"] is True
    assert m["runner"]["kind"] == "realtime" and m["runner"]["complete"] is True
    for f in ("config.yaml", "m1.csv", "m2.csv", "slave.csv", "columns.json"):
        assert (out / f).is_file()
    assert list((out / "figures").glob("*.png"))
    stats = read_stats(out)
    check_channels(stats, SMOKE_DELAYS)
    assert set(m["channels"]) == set(CHANNELS)
    # figures/network.png's titles: a constant delay is said to be one, with the offsets at
    # which messages were released and used (one tick later here), never a KS D of 1.000
    import re

    from dualtele.io.channel_figure import network_figure
    fig = network_figure(json.loads((out / "channels.json").read_text()), "smoke", 0.01)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert len(titles) == 6 and not any("KS" in t for t in titles), titles
    for t in titles:
        assert re.search(r": constant \d+ ms; released \+\d+\.\d\d ms, used \+\d+\.\d ms \(\d+ ticks?\) after it", t), t
    for n in ("m1", "m2", "slave"):
        t = m["timing"][n]
        assert t["period_error_p50_s"] is not None and t["deadline_misses"] >= 0
        # a host stall over timing.resync_after skips ticks (counted, never replayed)
        assert stats[n]["ticks"] + stats[n]["ticks_skipped"] == stats[n]["ticks_planned"] == 401
        data = read_timeseries(out / f"{n}.csv")
        assert len(data["t"]) == stats[n]["ticks"] and np.isfinite(data["x_x"]).all()
    cols = json.loads((out / "columns.json").read_text())
    assert set(cols) == {"m1", "m2", "slave"} and cols["slave"]["F_e_x"] == "N"


def _first_rx_seq(out, node, col):
    s = read_timeseries(out / f"{node}.csv")[col]
    nz = s[s > 0]
    return int(nz[0]) if nz.size else None


@pytest.mark.timeout(90)
@pytest.mark.parametrize("order", [("slave", "m1", "m2"), ("m2", "slave", "m1")], ids=["slave-first", "master2-first"])
def test_start_order(tmp_path, order):
    out = tmp_path / "run"
    with nodes(out, transport_overrides("order") + SHORT) as la:
        la.start_all(order, gap_s=1.0)
        codes = la.wait(timeout=60)
        log = "\n".join(la.log)
    assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
    first = order[0]
    assert f"{first}: waiting for" in log          # the first one said what it waited for
    stats = read_stats(out)
    for n in stats:
        assert stats[n]["ticks"] + stats[n]["ticks_skipped"] == stats[n]["ticks_planned"]
    check_channels(stats, SMOKE_DELAYS)
    # a common start: the first master message the slave used is one of the first few sent
    # (a master that started alone would have been ~100 ticks ahead after a 1 s gap)
    for m, col in (("m1", "rx_m1_seq"), ("m2", "rx_m2_seq")):
        seq = _first_rx_seq(out, "slave", col)
        assert seq is not None and seq <= 30, f"slave first used {m} seq {seq}"
    r = run_cli(["report", out], timeout=60)
    assert r.returncode == 0, r.stdout
    assert json.loads((out / "metrics.json").read_text())["within_limits"] is True


@pytest.mark.timeout(60)
def test_missing_peer_times_out(tmp_path):
    out = tmp_path / "run"
    with nodes(out, transport_overrides("missing", **{"transport.start_timeout": 2.0}) + SHORT) as la:
        la.start("slave")
        la.start("m1")
        codes = la.wait(timeout=40)
        log = "\n".join(la.log)
    assert codes == {"slave": 3, "m1": 3}, log
    assert "m2 never appeared" in log and "transport.start_timeout" in log
    assert "slave: waiting for m2" in log
    assert not (out / "slave.stats.json").exists()
    # a start that never happened leaves only the logs: nothing that blocks a retry (issue 18, item 13)
    assert sorted(p.name for p in out.iterdir()) == ["m1.log", "slave.log"]
    r = run_cli(["report", out], timeout=30)
    assert r.returncode == 2 and "the run never started" in r.stdout and "m1.log" in r.stdout


@pytest.mark.timeout(150)
def test_two_sessions_do_not_cross(tmp_path):
    """Two runs at once whose Zenoh sessions are linked (run B's nodes also connect to run
    A's): each sees only its own session's messages and tokens."""
    # B starts once A agreed its start, so the six processes do not all import and rendezvous
    # at once on two cores (that made links, and with them liveliness tokens, drop before the
    # start on a loaded machine). A then runs until B is done and is stopped (SIGINT: ramped
    # out, outputs written): the overlap must not depend on how long B's three interpreters
    # take to start. With A's run fixed at 6 s, B started 9-10 s after A beside four busy
    # loops, after A had finished, and no node was ever linked to the other run.
    # one key file for both runs: with a secret each (the launcher's default) they could not link
    import signal

    from dualtele.transport.security import write_key_file
    write_key_file(tmp_path / "keys.json")
    shared = [f"transport.keys={tmp_path / 'keys.json'}"]
    oa = transport_overrides("sessA") + SHORT + ["timing.duration=100"] + shared
    ob = transport_overrides("sessB") + SHORT + ["timing.duration=6"] + shared
    pa = int(next(o for o in oa if o.startswith("transport.base_port=")).split("=")[1])
    pb = int(next(o for o in ob if o.startswith("transport.base_port=")).split("=")[1])
    idx = {"m1": 0, "m2": 1, "slave": 2}
    with nodes(tmp_path / "a", oa) as la, nodes(tmp_path / "b", ob) as lb:
        for n in ("slave", "m1", "m2"):
            la.start(n)
        t_end = time.monotonic() + 40
        while time.monotonic() < t_end and not all(
                any("start agreed" in line for line in la.lines.get(n, [])) for n in ("slave", "m1", "m2")):
            time.sleep(0.05)
        for n in ("slave", "m1", "m2"):
            own = [f"tcp/127.0.0.1:{pb + idx[p]}" for p in idx if p != n]
            other = [f"tcp/127.0.0.1:{pa + i}" for i in range(3)]
            lb.start(n, overrides=[f"transport.connect=[{', '.join(own + other)}]"])
        cb = lb.wait(timeout=80)
        ca = la.stop(grace_s=20)
        log = "\n".join(la.log + lb.log)
    assert cb == {"slave": 0, "m1": 0, "m2": 0}, log
    assert ca == {n: 128 + signal.SIGINT for n in ("slave", "m1", "m2")}, log
    sa, sb = read_stats(tmp_path / "a"), read_stats(tmp_path / "b")
    # B's whole run lay inside A's (both epochs on this host's monotonic clock) ...
    a0, b0 = (min(s["start"]["epoch_mono_ns"] for s in st.values()) for st in (sa, sb))
    a1, b1 = (max(s["start"]["epoch_mono_ns"] + s["t_end_s"] * 1e9 for s in st.values()) for st in (sa, sb))
    assert a0 < b0 and b1 < a1, (a0, a1, b0, b1)
    # ... and the two Zenoh networks really were joined: while both ran (sampled 4 times a
    # second), every node was linked to at least two of the other run's nodes besides its own two
    for s in list(sa.values()) + list(sb.values()):
        b = s["bus"]
        assert b["zenoh_peers_max"] >= 4, b
    for stats in (sa, sb):
        # six node processes share two cores here (3x oversubscribed): isolation is the point,
        # so the delay check only guards against gross errors (a median 25 ms late was seen
        # once under outside load; a crossed session would show foreign or missing messages)
        check_channels(stats, SMOKE_DELAYS, median_extra=0.06)
        for s in stats.values():
            assert all(not e["alive"] or e["peer"] in ("m1", "m2", "slave") for e in s["peer_events"])
    assert sa["slave"]["session_id"] != sb["slave"]["session_id"]


@pytest.mark.timeout(120)
def test_three_network_namespaces(tmp_path):
    require_netns(bridge=True)
    out = tmp_path / "run"
    over = transport_overrides("netns") + SHORT
    port = int(next(o for o in over if o.startswith("transport.base_port=")).split("=")[1])
    with three_namespaces("n") as ns:
        listen = [f"transport.listen.{n}=[tcp/{addr}:{port}]" for n, (_, addr) in ns.items()]
        wrap = {n: ["ip", "netns", "exec", name] for n, (name, _) in ns.items()}
        with nodes(out, over + listen, wrap=wrap) as la:
            la.start_all()
            codes = la.wait(timeout=60)
            log = "\n".join(la.log)
    assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
    stats = read_stats(out)
    check_channels(stats, SMOKE_DELAYS)
    assert all(s["bus"]["zenoh_peers_at_start"] == 2 for s in stats.values())


@pytest.mark.timeout(30)
def test_node_rejects_bad_use(tmp_path):
    r = run_cli(["node", "master3", SMOKE, "--out", tmp_path], timeout=20)
    assert r.returncode == 2
    r = run_cli(["report", tmp_path / "nothing"], timeout=20)
    assert r.returncode == 2 and "no such run folder" in r.stdout and "Traceback" not in r.stdout


@pytest.mark.timeout(90)
def test_ctrl_c_stops_all_three_and_keeps_outputs(tmp_path):
    """SIGINT to `dualtele launch` (a terminal's Ctrl-C): the three nodes stop early, still
    write their outputs, and the exit codes say so. Stop means safe: each ramped its device
    out over safety.stop_ramp (0.1 s = 10 ticks): its last row is in safe mode with the law
    faded out and a zero command (issue 12, section 4)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from dualtele.runtime.launcher import cli_command
    out = tmp_path / "run"
    args = ["launch", str(SMOKE), "--out", str(out)]
    for o in transport_overrides("sigint") + ["timing.duration=60", "output.figures=false"]:
        args += ["--set", o]
    with reaped(subprocess.Popen([*cli_command(sys.executable), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True, start_new_session=True)) as p:
        lines = []
        for line in p.stdout:                      # bounded by the test timeout
            lines.append(line)
            if "start agreed" in line and sum("start agreed" in x for x in lines) == 3:
                break
        time.sleep(1.0)
        os.kill(p.pid, signal.SIGINT)
        rest, _ = p.communicate(timeout=45)
        log = "".join(lines) + rest
    assert p.returncode == 128 + signal.SIGINT, log
    stats = read_stats(out)
    for n, s in stats.items():
        assert s["exit"]["code"] == 128 + signal.SIGINT, (n, s["exit"])
        assert 0 < s["ticks"] < s["ticks_planned"]
        d = read_timeseries(out / f"{n}.csv")
        assert len(d["t"]) == s["ticks"]
        assert s["ramp_ticks"] == 10
        cmd = ("tau_1", "tau_2") if n == "slave" else ("F_cmd_x", "F_cmd_y")
        assert d["engage"][-1] == 0.0 and d["safe"][-1] == 1.0, n
        assert d[cmd[0]][-1] == 0.0 and d[cmd[1]][-1] == 0.0, n
    m = json.loads((out / "metrics.json").read_text())
    assert m["runner"]["complete"] is False


@pytest.mark.timeout(200)
def test_agrees_with_lockstep_exp1(tmp_path):
    """Experiment 1 (100 Hz, as in the paper; shortened to 8 s): three processes over Zenoh
    against the lock-step runner of the same config. The delays (400 ms) are multiples of
    the tick, so both see each message at the same tick unless transport + stall exceed a
    tick; the slave positions and F_e agree within 5 % NRMSE (measured: ~0.3 %)."""
    from dualtele.config import load_config
    from dualtele.io.timeseries import vec
    from dualtele.runtime.lockstep import run
    from dualtele.runtime.report import nrmse_between
    from mp_helpers import ROOT
    cfg_path = ROOT / "configs" / "paper" / "exp1.yaml"
    over = ["timing.duration=8", "output.figures=false"]
    ls = run(load_config(cfg_path, over))
    out = undisturbed_run(tmp_path, "agree", over, cfg_path)
    rt = read_timeseries(out / "slave.csv")
    assert len(rt["t"]) == len(ls.data["slave"]["t"])
    for name in ("x", "F_e"):
        e = nrmse_between(vec(rt, name), vec(ls.data["slave"], name))
        print(f"exp1 three-process vs lock-step NRMSE {name}: {e * 100:.3f} %")
        assert e is not None and e <= 0.05
