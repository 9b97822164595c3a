"""Channel models (network/model.py through transport/delay.py's Shim): each impairment's
statistics against its definition, determinism, ordering, profiles, validation, the bounded
statistics, and the lock-step runs of configs/network/."""

from __future__ import annotations

import json
import math
import tracemalloc

import numpy as np
import pytest
from scipy import stats as sps

from dualtele.config import ConfigError, load_config
from dualtele.messages.codec import encode
from dualtele.network.hist import HR, HS, hist_add, new_arrays
from dualtele.network.model import link_model
from dualtele.io.channel_stats import ks_two_sample, summary
from dualtele.topology import payload_size
from dualtele.transport.delay import Shim
from dualtele.transport.inbox import Inbox

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
EXP1 = ROOT / "configs" / "paper" / "exp1.yaml"
MS = 1_000_000
TS = 10 * MS


def model(over, sender="m1", receiver="slave", base=EXP1, measure_only=False):
    return link_model(load_config(base, over), sender, receiver, measure_only)


def feed(m, n, ts=TS, arrival_extra=0):
    """n messages seq 1..n sent every ts: (seq, releases, configured delays) of what the shim passes."""
    sh = Shim(m)
    out = []
    for k in range(1, n + 1):
        t = k * ts
        before = len(sh)
        sh.offer(t + arrival_extra, encode("m1", k, t, np.zeros(payload_size("m1"))))
        for rel, (arr, ref, _) in sh.line.pop_ready(1 << 62) if len(sh) > before else []:
            out.append((k, rel - t, ref))
    return sh, out


def delays_of(m, n=20000):
    _, out = feed(m, n)
    return np.array([d for _, d, _ in out]) / 1e9


@pytest.mark.parametrize("dist,ref", [
    ("uniform", lambda j: sps.uniform(0.4 - j, 2 * j).cdf),
    ("normal", lambda j: sps.norm(0.4, j).cdf),
])
def test_jitter_follows_its_distribution(dist, ref):
    j = 0.01
    d = delays_of(model([f"network.all.delay.jitter={j}", f"network.all.delay.distribution={dist}",
                         "network.all.ordering=udp-like"]))
    D = sps.kstest(d, ref(j)).statistic
    # 20000 draws: the KS statistic of a correct sampler is below 1.63/sqrt(n) = 0.0115 at 99 %
    assert D < 0.0115, D
    assert abs(d.mean() - 0.4) < 4 * j / math.sqrt(d.size)


def test_pareto_normal_is_the_netem_like_mix_and_floored():
    j = 0.02
    d = delays_of(model([f"network.all.delay.jitter={j}", "network.all.delay.distribution=pareto-normal",
                         "network.all.ordering=udp-like", "network.all.delay.floor=0.39"]))
    r = np.random.default_rng(0)
    x = 0.25 * r.standard_normal(200_000) + 0.75 * (4 / 3) * ((1 - r.random(200_000)) ** (-1 / 3) - 1.5)
    ref = np.maximum(0.4 + j * np.clip(x, -8, 8), 0.39)
    assert d.min() >= 0.39 - 1e-9 and np.mean(d == 0.39) > 0.05      # the floor holds and is reached
    assert sps.ks_2samp(d, ref).statistic < 0.015
    assert np.percentile(d, 99.9) - 0.4 > 5 * (0.4 - np.percentile(d, 0.1)) / 2   # a heavy right tail


def test_bernoulli_and_gilbert_elliott_loss_rates():
    n = 40000
    sh, out = feed(model(["network.all.loss.p=0.1"]), n)
    assert abs(sh.lost / n - 0.1) < 4 * math.sqrt(0.1 * 0.9 / n)
    p_gb, p_bg = 0.02, 0.25
    sh, out = feed(model([f"network.all.loss.burst.p_gb={p_gb}", f"network.all.loss.burst.p_bg={p_bg}"]), n)
    pi_bad = p_gb / (p_gb + p_bg)                            # stationary share of the bad state (loss_bad 1)
    assert abs(sh.lost / n - pi_bad) < 0.015
    seqs = np.array([k for k, _, _ in out])
    gaps = np.diff(seqs) - 1
    bursts = gaps[gaps > 0]
    assert abs(bursts.mean() - 1 / p_bg) < 0.6              # bursts of geometric length, mean 1 / p_bg


def test_outage_loses_exactly_its_window_and_duplicates_have_their_own_delay():
    sh, out = feed(model(["network.all.loss.outages=[[1.0, 1.5]]"]), 300)
    got = {k for k, _, _ in out}
    assert got == set(range(1, 301)) - set(range(100, 150))   # send times 1.00 .. 1.49 s
    sh, out = feed(model(["network.all.duplicate=0.2", "network.all.delay.jitter=0.005",
                          "network.all.ordering=udp-like"]), 5000)
    assert abs(sh.duplicated / 5000 - 0.2) < 0.03
    by_seq: dict[int, list] = {}
    for k, d, _ in out:
        by_seq.setdefault(k, []).append(d)
    twice = [v for v in by_seq.values() if len(v) == 2]
    assert len(twice) == sh.duplicated and all(a != b for a, b in twice)


def test_a_duplicate_draws_its_jitter_from_its_own_streams():
    """Copy 1 of a message takes its jitter from the dup_jitter stream, not from the loss or
    Gilbert-Elliott streams of the same message (which would tie its delay to whether, and in
    which state, the original was lost)."""
    from dualtele.network.model import delay_ns
    from dualtele.network.rng import ST, uniform
    m = model(["network.all.duplicate=0.2", "network.all.delay.jitter=0.005", "network.all.delay.distribution=uniform"])
    base, j = 0.4, 0.005
    for seq in range(1, 200):
        for copy, stream in ((0, ST.jitter), (1, ST.dup_jitter)):
            u = uniform(m.key, np.uint64(seq), stream)
            assert delay_ns(m.P, m.key, np.int64(seq), 0.0, copy) == round((base + j * (2.0 * u - 1.0)) * 1e9)


def test_same_seed_same_impairments_other_seed_or_direction_others():
    over = ["network.all.delay.jitter=0.01", "network.all.loss.p=0.2"]
    a = feed(model(over), 2000)[1]
    assert a == feed(model(over), 2000)[1]
    assert a != feed(model(over + ["timing.seed=2"]), 2000)[1]
    assert a != feed(model(over, "slave", "m1"), 2000)[1]


def test_fifo_never_overtakes_udp_like_reorders_and_the_inbox_counts_it():
    over = ["network.all.delay.jitter=0.01"]
    _, out = feed(model(over), 3000, arrival_extra=123)
    rel = np.array([k * TS + d for k, d, _ in out])
    assert np.all(np.diff(rel) >= 0)                                     # release = max(own, previous)
    assert all(d - 123 >= ref - 1 for _, d, ref in out)                  # never before its configured delay
    m = model(over + ["network.all.ordering=udp-like"])
    box = Inbox("slave", {"m1": m, "m2": 0})
    n = 3000
    for k in range(1, n + 1):
        box.deliver("m1", k * TS, encode("m1", k, k * TS, np.zeros(payload_size("m1"))))
        box.poll(k * TS)
    box.poll(1 << 50)
    ch = box.channels["m1"]
    # neighbours 10 ms apart with N(0, 10 ms) delays each: P(the later overtakes) = P(N(0, 14.1 ms) > 10 ms)
    p = 1 - sps.norm.cdf(10 / (10 * math.sqrt(2)))
    assert ch.drops["reordered"] / n == pytest.approx(p, abs=0.04)
    rec = box.delay_stats()["m1->slave"]
    assert rec["network"]["reordered"] == ch.drops["reordered"] and rec["accepted"] + ch.drops["reordered"] == n


@pytest.mark.parametrize("profile,expect", [
    ("{kind: sine, amplitude: 0.05, freq: 0.5, offset: 0.2}", lambda t: 0.2 + 0.05 * np.sin(np.pi * t)),
    ("{kind: waypoints, points: [[0, 0.1], [10, 0.3]]}", lambda t: np.interp(t, [0, 10], [0.1, 0.3])),
])
def test_profiles_set_the_delay_at_the_send_time(profile, expect):
    _, out = feed(model([f"network.all.delay.profile={profile}", "network.all.ordering=udp-like"]), 800)
    k = np.array([k for k, _, _ in out])
    d = np.array([d for _, d, _ in out]) / 1e9
    np.testing.assert_allclose(d, expect(k * TS / 1e9), atol=1e-9)


def test_csv_trace_and_its_validation(tmp_path):
    (tmp_path / "trace.csv").write_text("t,d\n0,0.1\n5,0.2\n")
    cfg = tmp_path / "c.yaml"
    body = EXP1.read_text()

    def write(trace_line):
        cfg.write_text(body + f"network:\n  d1:\n    delay: {{profile: {trace_line}}}\n")
        return cfg
    m = link_model(load_config(write("{kind: csv, path: trace.csv, column: d}")), "slave", "m1")
    _, out = feed(m, 400)
    assert out[-1][1] / 1e9 == pytest.approx(0.1 + 0.1 * 4.0 / 5, abs=1e-9)     # t = 4 s
    for text, what in [("t,d\n0,0.1\n5,0.2\n3,0.1\n", "strictly increasing"), ("t,d\n0,0.1\n5,nan\n", "non-finite"),
                       ("t,d\n0,0.1\n5,-0.2\n", "below 0")]:
        (tmp_path / "trace.csv").write_text(text)
        with pytest.raises(ConfigError) as e:
            load_config(write("{kind: csv, path: trace.csv, column: d}"))
        assert "network.d1.delay.profile" in str(e.value) and "trace.csv" in str(e.value) and what in str(e.value)
    with pytest.raises(ConfigError) as e:
        load_config(write("{kind: csv, path: missing.csv, column: d}"))
    assert "network.d1.delay.profile" in str(e.value) and "missing.csv" in str(e.value)


@pytest.mark.parametrize("over,field", [
    ("network.all.delay.jitter=-0.01", "network.all.delay.jitter"),
    ("network.d2.loss.p=1.5", "network.d2.loss.p"),
    ("network.m1_to_slave.duplicate=.nan", "network.m1_to_slave.duplicate"),
    ("network.all.loss.burst={p_gb: 0.1, p_bg: -1}", "network.all.loss.burst.p_bg"),
    ("network.all.loss.outages=[[2, 1]]", "network.all.loss.outages"),
    ("network.all.delay.base=.inf", "network.all.delay.base"),
])
def test_bad_parameters_name_their_field(over, field):
    with pytest.raises(ConfigError) as e:
        load_config(EXP1, [over])
    assert field in str(e.value) and str(EXP1) in str(e.value)


def test_cli_exits_2_on_a_bad_network_block():
    from click.testing import CliRunner

    from dualtele.cli import cli
    r = CliRunner().invoke(cli, ["validate", str(EXP1), "--set", "network.all.loss.p=2"])
    assert r.exit_code == 2 and "network.all.loss.p" in r.output and "Traceback" not in r.output


def test_histogram_figures_exact_and_within_resolution():
    H, A, G = new_arrays()
    v = np.random.default_rng(3).lognormal(np.log(0.05e9), 0.5, 50_000).astype(np.int64)
    for x in v:
        hist_add(H, A, HR.delay, int(x))
    s = summary(H[HR.delay], A[HR.delay])
    assert s["n"] == v.size and s["min"] == v.min() * 1e-9 and s["max"] == v.max() * 1e-9
    assert s["mean"] == pytest.approx(v.mean() * 1e-9, rel=1e-12)
    for q in (50, 99):
        assert s[f"p{q}"] == pytest.approx(np.percentile(v, q) * 1e-9, rel=1.5e-3)
    # negative values (errors) mirror: -1 .. -5 ms
    H, A, G = new_arrays()
    for x in range(-5 * MS, -MS, 997):
        hist_add(H, A, 1, x)
    assert summary(H[1], A[1])["p50"] == pytest.approx(-3e-3, rel=2e-3)
    assert A[1, HS.min] == -5 * MS and A[1, HS.max] < -MS + 997 and A[1, HS.n] > 0
    assert ks_two_sample(H[1], H[1])["D"] == 0.0


def test_statistics_memory_does_not_grow_with_the_run():
    m = model(["network.all.delay.jitter=0.002", "network.all.loss.p=0.01", "network.all.ordering=udp-like"])
    box = Inbox("slave", {"m1": m, "m2": 0})
    msg = [encode("m1", k, k * MS, np.zeros(payload_size("m1"))) for k in range(1, 4001)]

    def run(k0, n):
        for k in range(k0, k0 + n):
            box.deliver("m1", k * MS, msg[(k - 1) % 4000][:8] + k.to_bytes(8, "little") + (k * MS).to_bytes(8, "little")
                        + msg[0][24:])
            box.poll(k * MS)
    tracemalloc.start()
    run(1, 20000)        # warm: the 0.4 s of messages in flight (~400), every bin the channel uses touched
    a = tracemalloc.get_traced_memory()[0]
    run(20001, 50_000)
    grown = tracemalloc.get_traced_memory()[0] - a
    tracemalloc.stop()
    assert box.channels["m1"].accepted > 30_000            # (the rest lost or overtaken)
    assert grown < 16_000, f"{grown} bytes for 50 000 more messages"   # a per-message array would be >= 400 kB


def test_lockstep_runs_of_the_network_configs(tmp_path):
    """Reproducible, and each scenario does what its file says."""
    from dualtele.runtime.lockstep import run
    cfg = load_config(ROOT / "configs" / "network" / "wifi.yaml", ["timing.duration=6", "output.figures=true"])
    a = run(cfg, tmp_path / "a")
    b = run(cfg)
    for n in a.data:
        for c in a.data[n]:
            np.testing.assert_array_equal(a.data[n][c], b.data[n][c])
    ch = a.metrics["channels"]["m1->slave"]
    assert ch["network"]["lost"] > 0 and ch["network"]["reordered"] > 0
    assert ch["network"]["ks_released_vs_configured"]["D"] == 0.0     # lock-step: zero-latency transport
    assert (tmp_path / "a" / "figures" / "network.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "a" / "channels.json").read_text())["m1->slave"]["network"]["lost"] > 0
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["channels"]["m1->slave"]["lost"] > 0
    out = run(load_config(ROOT / "configs" / "network" / "outage.yaml", ["timing.duration=14"]))
    for n in ("m1", "m2", "slave"):
        ev = [e for e in out.metrics["safety"][n]["events"] if "safe" in e]
        assert [e["safe"] for e in ev] == [True, False], ev          # safe during the outage, then back
        assert 10.1 <= ev[0]["t_s"] <= 10.4 and 11.5 <= ev[1]["t_s"] <= 12.0
    assert out.metrics["within_limits"]


def test_network_figure_of_constant_delays_has_plain_axes_and_says_constant():
    """Constant delays (experiment 1, 400 ms on every channel, lock-step): each panel says
    "constant 400 ms" and that every message was released and used at it, on a plain axis (no
    offset such as 1e-6+4.00000001e2), and shows no KS statistic (of a point mass, meaningless);
    a channel model's panel keeps its KS and its plain axis of delays."""
    from dualtele.io.channel_figure import network_figure
    from dualtele.runtime.lockstep import run
    cfg = load_config(EXP1, ["timing.duration=1.5", "output.figures=false"])
    res = run(cfg)
    fig = network_figure(res.metrics["channels"], "exp1", cfg.timing.Ts)
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 6
    for ax in panels:
        assert ax.xaxis.get_major_formatter().get_offset() == "", ax.get_title()
        assert ax.get_title().endswith("constant 400 ms; every message released and used at it"), ax.get_title()
        assert "KS" not in ax.get_title() and "400 ms" in ax.get_xlabel()
    wifi = load_config(ROOT / "configs" / "network" / "wifi.yaml", ["timing.duration=2", "output.figures=false"])
    fig = network_figure(run(wifi).metrics["channels"], "wifi", wifi.timing.Ts)
    fig.canvas.draw()
    for ax in (a for a in fig.axes if a.get_visible()):
        assert "KS D 0.000" in ax.get_title() and "latency" not in ax.get_title()      # lock-step: none on top
        assert ax.xaxis.get_major_formatter().get_offset() == ""
