"""Stale and lost peers, safe modes, ramps and limits: the pure cores, then the lock-step
runner with a peer's messages cut (exact, simulated clock: no timing tolerances needed)."""

from __future__ import annotations

import numpy as np
import pytest

from dualtele.config import load_config
from dualtele.io.timeseries import vec
from dualtele.runtime.lockstep import run
from dualtele.safety.laws import master_safe_force, slave_hold_acceleration
from dualtele.safety.ramp import Engagement
from dualtele.safety.watchdog import LOST, OK, STALE, Watchdog
from mp_helpers import SMOKE

MS = 1_000_000


def test_watchdog_arrival_gaps():
    w = Watchdog(["a", "b"], gap_s=0.1, first_s=10.0)
    assert w.update(50 * MS, {}) == {}                       # within the start grace
    assert w.update(101 * MS, {"a": (60 * MS, None)}) == {"b": (OK, STALE)}   # b never sent
    ch = w.update(161 * MS, {"a": (60 * MS, None), "b": (150 * MS, None)})
    assert ch == {"a": (OK, STALE), "b": (STALE, OK)}
    # arrivals fine but nothing released/accepted for longer than the gap (garbage, or a hole
    # reaching the controller): stale as well
    ch = w.update(400 * MS, {"a": (399 * MS, 250 * MS), "b": (399 * MS, 390 * MS)})
    assert ch == {}                                          # a stays stale (release gap), b ok
    assert w.status == {"a": STALE, "b": OK}
    w.mark_lost("b")
    assert w.update(401 * MS, {"a": (401 * MS, 401 * MS), "b": (401 * MS, 401 * MS)}) == \
        {"a": (STALE, OK), "b": (OK, LOST)}
    assert w.update(402 * MS, {"b": (402 * MS, 402 * MS)}) == {"a": (OK, STALE)}   # fresh links do not revive b
    assert w.status["b"] == LOST                             # sticky


def test_watchdog_a_peer_never_heard_from_is_lost_after_the_first_message_bound():
    w = Watchdog(["a", "b"], gap_s=0.1, first_s=0.5)
    # arrivals every tick, nothing released yet (a long delay): neither stale nor lost before the bound
    assert w.update(500 * MS, {"a": (499 * MS, None), "b": (499 * MS, None)}) == {}
    assert w.quiet_until({"a": (499 * MS, None), "b": (499 * MS, 499 * MS)}) == 500 * MS
    # b's first message is released just before the bound passes; a never delivers
    assert w.update(501 * MS, {"a": (500 * MS, None), "b": (500 * MS, 500 * MS)}) == {"a": (OK, LOST)}
    assert w.silent == {"a"} and w.lost == {"a"}
    assert w.update(900 * MS, {"a": (899 * MS, 899 * MS), "b": (899 * MS, 899 * MS)}) == {}   # sticky
    assert w.status == {"a": LOST, "b": OK}


def test_engagement_ramps_linearly_and_stays_bounded():
    e = Engagement(ramp_in_s=0.1, ramp_out_s=0.05, Ts=0.01)
    ups = [e.step(False) for _ in range(12)]
    assert ups[:10] == pytest.approx(np.arange(1, 11) / 10) and ups[-1] == 1.0
    downs = [e.step(True) for _ in range(7)]
    assert downs[:5] == pytest.approx([0.8, 0.6, 0.4, 0.2, 0.0], abs=1e-12) and downs[-1] == 0.0
    assert Engagement(0.0, 0.0, 0.01).step(False) == 1.0       # ramp time 0: a jump


def test_safe_laws():
    xd = np.array([0.2, -0.1])
    f = master_safe_force(np.zeros(2), xd, g=0.0, damping=2.0)
    assert f == pytest.approx([-0.4, 0.2])                    # opposes the motion
    assert master_safe_force(np.ones(2), xd, g=1.0, damping=2.0) == pytest.approx([1, 1])
    a = slave_hold_acceleration(np.array([0.01, 0.0]), np.array([0.0, 0.1]), np.zeros(2), 100.0, 20.0)
    assert a == pytest.approx([-1.0, -2.0])


def smoke(*over):
    return load_config(SMOKE, ["output.figures=false", "timing.duration=3.0", *over])


def cut(sender: str, t0: float, t1: float):
    """Drop every publication of `sender` in [t0, t1) s."""
    def tamper(n, t_ns, payload):
        return None if n == sender and t0 <= t_ns * 1e-9 < t1 else payload
    return tamper


def test_stale_peer_masters_ramp_out_slave_holds_then_resume():
    cfg = smoke()
    s = cfg.safety
    res = run(cfg, tamper=cut("m2", 1.0, 1.6))
    d, Ts = res.data, cfg.timing.Ts
    t = d["slave"]["t"]
    for n in ("m1", "slave"):      # both see m2 go silent: safe within one gap (+ one tick)
        safe = d[n]["safe"] > 0.5
        assert not safe[t < 1.0].any()
        on = t[safe][0]
        assert 1.0 + s.stale_gap <= on + 1e-9 <= 1.0 + s.stale_gap + 2 * Ts
        ev = res.metrics["safety"][n]["events"]
        assert ev[0]["peer"] == "m2" and ev[0]["to"] == "stale" and ev[0]["t_s"] == pytest.approx(on)
        # resumed: data flows again from 1.6 s, the shim releases it d later (d unknown to the node)
        off = t[(t > on) & ~safe][0]
        assert 1.6 <= off <= 1.6 + cfg.delays.d3 + cfg.delays.d2 + 2 * Ts
        g = d[n]["engage"]
        # ramp out within ramp_out, back to 1 within ramp_in after leaving safe mode
        assert np.all(g[(t >= on + s.ramp_out + Ts) & safe] == 0.0)
        assert np.all(g[t >= off + s.ramp_in + Ts] == 1.0)
        assert np.max(np.abs(np.diff(g))) <= Ts / min(s.ramp_in, s.ramp_out) + 1e-12   # never a jump
    # master 1: the reflected force it applies (g r) is zero while safe
    m1 = d["m1"]
    applied = vec(m1, "r") * m1["engage"][:, None]
    full_out = (m1["engage"] == 0.0)
    assert full_out.sum() > 20 and np.all(applied[full_out] == 0.0)
    # the slave holds where it went safe: drift stays small while m1's hand keeps moving
    sl = d["slave"]
    held = sl["safe"] > 0.5
    x = vec(sl, "x")
    x_on = x[np.argmax(held)]
    drift = np.max(np.linalg.norm(x[held] - x_on, axis=1))
    moving = np.max(np.linalg.norm(vec(m1, "x")[held] - vec(m1, "x")[np.argmax(held)], axis=1))
    assert drift < 0.2 * moving + 1e-4, (drift, moving)
    assert res.metrics["safety"]["stop"] is None and res.metrics["within_limits"]


def test_on_stale_stop_names_the_peer_and_keeps_the_data(tmp_path):
    cfg = smoke("safety.on_stale=stop")
    res = run(cfg, out_dir=tmp_path / "r", tamper=cut("slave", 1.0, 9.0))
    stop = res.metrics["safety"]["stop"]
    assert stop and "slave" in stop and "on_stale" in stop
    n = len(res.data["m1"]["t"])
    assert res.data["m1"]["t"][-1] == pytest.approx(1.0 + cfg.safety.stale_gap + cfg.safety.lost_hold,
                                                    abs=3 * cfg.timing.Ts)
    from dualtele.io.timeseries import read_timeseries
    assert len(read_timeseries(tmp_path / "r" / "m1.csv")["t"]) == n     # every recorded row on disk


def test_start_ramps_in():
    cfg = smoke("timing.duration=0.5")
    d = run(cfg).data
    for n in ("m1", "m2", "slave"):
        g = d[n]["engage"]
        k = int(round(cfg.safety.ramp_in / cfg.timing.Ts))
        assert g[0] == pytest.approx(1 / k) and g[k - 1] == pytest.approx(1.0) and np.all(g[k:] == 1.0)
        assert not (d[n]["safe"] > 0).any()


def test_force_and_torque_limits_are_applied_and_counted():
    cfg = smoke("m1.force_limit=0.07", "slave.torque_limit=0.05", "timing.duration=2.0")   # below the run's peaks
    res = run(cfg)
    f = np.linalg.norm(vec(res.data["m1"], "F_cmd"), axis=1)
    assert f.max() <= 0.07 + 1e-12
    tau = np.abs(vec(res.data["slave"], "tau", ("1", "2")))
    assert tau.max() <= 0.05 + 1e-12
    for n in ("m1", "slave"):
        lim = res.metrics["safety"][n]["limited_ticks"]
        assert lim == int(res.data[n]["saturated"].sum()) and lim > 0
    assert res.metrics["safety"]["m2"]["limited_ticks"] == int(res.data["m2"]["saturated"].sum())


def test_garbage_from_a_peer_is_dropped_counted_and_never_used():
    """m2's publications replaced by absurd ones from 1 s on: dropped with their reason, the
    receivers see no new m2 data (release gap) and go safe; nothing absurd reaches a column."""
    import struct

    from dualtele.messages.codec import HEADER

    def tamper(n, t_ns, payload):
        if n == "m2" and t_ns >= 1_000_000_000:
            b = bytearray(payload)
            struct.pack_into("<d", b, HEADER.size, 50.0)      # x_meas = 50 m (the payload's first value)
            return bytes(b)
        return payload
    cfg = smoke("timing.duration=2.0")
    res = run(cfg, tamper=tamper)
    for n in ("m1", "slave"):
        drops = res.metrics["safety"][n]["drops"]["m2"]
        d = cfg.delays.d3 if n == "m1" else cfg.delays.d2
        released = int(round((1.0 - d) / cfg.timing.Ts)) + 1     # sent in [1, 2 - d] s: out of the shim by the end
        assert drops == {"absurd_position": released}
        col = "rx_m2_x_meas_x"
        assert np.max(np.abs(res.data[n][col])) < 1.0
        assert (res.data[n]["safe"] > 0).any()


# ------------------------------------------------------------------ a channel that never delivers
def test_a_channel_that_never_delivers_loses_the_peer(tmp_path):
    """The issue's command: d1 = 10 s, longer than the 4 s run. Master 1 and the slave never hear
    from each other: both call the other lost first_message_timeout after t = 0, hold safe
    lost_hold, and the run stops, says why and exits 6; master 2 hears both and stays fine."""
    import json

    from mp_helpers import run_cli
    out = tmp_path / "r"
    r = run_cli(["run", SMOKE, "--set", "delays.d1=10", "--set", "output.figures=false", "--out", out,
                 "--no-progress"], timeout=240)
    assert r.returncode == 6, r.stdout
    assert "STOPPED EARLY" in r.stdout and "stable" not in r.stdout.split("STOPPED EARLY")[0], r.stdout
    assert "lost peer" in r.stdout and "safety.first_message_timeout = 2 s" in r.stdout, r.stdout
    assert "Traceback" not in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["within_limits"] is False and m["runner"]["complete"] is False
    s = m["safety"]
    assert s["m1"]["status"]["slave"] == "lost" and s["slave"]["status"]["m1"] == "lost"
    assert s["m1"]["never_heard"] == ["slave"] and s["slave"]["never_heard"] == ["m1"] and s["m2"]["never_heard"] == []
    first = next(e for e in s["m1"]["events"] if e.get("to") == "lost")
    assert first["t_s"] == pytest.approx(2.01)                      # the first tick after the 2 s bound
    assert s["m1"]["safe_ticks"] == 31 and s["m2"]["safe_ticks"] == 0      # held 0.3 s, then stopped
    assert m["duration_s"] == pytest.approx(2.31)


def test_a_delay_just_under_the_first_message_bound_is_not_flagged():
    cfg = smoke("delays.d1=1.99")            # its first message comes out of the delay line at t = 1.99 s
    res = run(cfg)
    s = res.metrics["safety"]
    assert s["stop"] is None and res.metrics["runner"]["complete"] is not False
    for n in ("m1", "m2", "slave"):
        assert s[n]["never_heard"] == [] and "lost" not in s[n]["status"].values(), (n, s[n]["status"])
    assert res.data["m1"]["rx_slave_seq"][res.data["m1"]["t"] < 1.99].max() == 0      # nothing before it
    assert res.data["m1"]["t"][-1] == pytest.approx(cfg.timing.duration)


PAPER_AND_NETWORK = sorted(str(p) for d in ("paper", "network") for p in (SMOKE.parent / d).glob("*.yaml"))


@pytest.mark.parametrize("path", PAPER_AND_NETWORK, ids=lambda p: p.rsplit("/", 2)[-2] + "/" + p.rsplit("/", 1)[-1])
def test_paper_and_network_configs_pass_the_first_message_bound_with_margin(path):
    """Every channel of the paper's experiments and of configs/network/* delivers its first
    message well within the default bound (at most 0.5 s: exp2/exp3's d3; the network
    profiles ~0.12 s with losses): within half of it, and nobody is lost."""
    cfg = load_config(path, ["timing.duration=2.5", "output.figures=false"])
    bound = cfg.safety.first_message_timeout
    res = run(cfg)
    assert res.metrics["safety"]["stop"] is None
    for n, d in res.data.items():
        assert res.metrics["safety"][n]["never_heard"] == []
        for col in (c for c in d if c.startswith("rx_") and c.endswith("_seq")):
            first = d["t"][np.argmax(d[col] > 0)]
            assert d[col].max() > 0 and first <= 0.5 * bound, (n, col, first)


def test_validate_warns_of_a_channel_slower_than_the_first_message_bound():
    """`validate` still says ok (a run may mean it), but names the direction whose delay is not
    below safety.first_message_timeout; the paper's delays draw no warning."""
    from click.testing import CliRunner

    from dualtele.cli import cli
    smoke = str(SMOKE)
    r = CliRunner().invoke(cli, ["validate", smoke, "--set", "d1=10"])
    assert r.exit_code == 0 and ": ok (" in r.output, r.output
    assert "warning: m1->slave is delayed 10 s" in r.output and "first_message_timeout = 2 s" in r.output, r.output
    r = CliRunner().invoke(cli, ["validate", smoke, "--set", "d1=10", "--set", "safety.first_message_timeout=12"])
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    r = CliRunner().invoke(cli, ["validate", smoke])
    assert r.exit_code == 0 and "warning" not in r.output, r.output
