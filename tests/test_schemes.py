"""The baseline schemes (docs/schemes.md): each core against a step computed by hand, the
channels' energy balance in long runs against a hard environment, the direct scheme's
divergence under the paper's delays, the per-scheme wire format, and `dualtele compare`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dualtele.control.baseline import device_force, pd_axis
from dualtele.control.tdpa import admittance_pc, book, impedance_pc
from dualtele.control.wave import far_end, junction_axis, master_end, power
from dualtele.devices.interfaces import OBS_XD
from dualtele.runtime.lockstep import build_nodes, run
from dualtele.schemes import registry
from dualtele.topology import NODES, layout, payload_size

BASELINES = tuple(s for s in registry.builtin_names() if s != "paper")

QUIET = ["m1.noise.position=0", "m1.noise.velocity=0", "m2.noise.position=0", "m2.noise.velocity=0",
         "m1.force_source=sensor", "m2.force_source=sensor", "alpha=0.7", "output.figures=false"]


def _node(paper, scheme: str, name: str, *extra: str):
    cfg = paper("exp1", f"scheme={scheme}", *QUIET, *extra)
    devs, nodes = build_nodes(cfg)
    node = nodes[name]
    return cfg, node, devs[name], np.zeros(len(node.layout))


def _put(lay, row, name: str, value) -> None:
    row[lay[name]] = value


def test_paper_layout_and_kinds_unchanged():
    """The paper's messages are the wire format v2 has always had: kinds 1 and 2, 10 and 6
    values; each baseline's are sized by its own declaration, with kinds of its own."""
    from dualtele.messages.codec import DecodeError, decode, encode, kind_of
    assert [kind_of(n) for n in NODES] == [1, 1, 2]
    assert [payload_size(n) for n in NODES] == [10, 10, 6]
    kinds = {s: (kind_of("m1", s), kind_of("slave", s)) for s in registry.builtin_names()}
    assert len({k for ks in kinds.values() for k in ks}) == 2 * len(kinds)     # no two schemes share a kind
    assert all(1 <= k <= 255 for ks in kinds.values() for k in ks) and kinds["paper"] == (1, 2)
    msg = encode("m1", 1, 0, np.zeros(payload_size("m1", "wave")), scheme="wave")
    assert decode(msg, expect="m1", scheme="wave").field("wave_s").shape == (2,)
    with pytest.raises(DecodeError) as e:
        decode(msg, expect="m1")                      # a paper node reading a wave master
    assert e.value.reason == "kind" and "wave" in str(e.value)
    for s in BASELINES:      # every scheme records the paper's objectives under the same names
        for n in NODES:
            assert {"x", "x_des", "r", "F_h_hat"} <= set(layout(n, s).index) if n != "slave" else \
                {"x", "x_sd", "F_ed", "e", "F_e_hat"} <= set(layout(n, s).index)


def test_shared_kernels_by_hand():
    # device force: -g f plus (1 - g) damping, then the norm limit
    assert device_force(3.0, 4.0, 1.0, 0.0, 1.0, 1.0, 5.0, 10.0) == (-3.0, -4.0, 1.0, False)
    c0, c1, k, sat = device_force(6.0, 8.0, 0.0, 0.0, 1.0, 1.0, 0.0, 5.0)
    assert (c0, c1, k, sat) == pytest.approx((-3.0, -4.0, 0.5, True))
    assert device_force(2.0, 0.0, 1.0, 0.0, 0.5, 0.5, 4.0, 10.0)[:2] == pytest.approx((-1.0 - 2.0, 0.0))
    assert pd_axis(100.0, 10.0, 0.02, 0.1, 0.01, 0.3) == pytest.approx(100 * 0.01 + 10 * -0.2)


def test_direct_tick_by_hand(paper):
    cfg, m2, dev, row = _node(paper, "direct", "m2")
    lay = m2.layout
    _put(lay, row, "rx_slave_F_e_used", (2.0, -1.0))
    _put(lay, row, "rx_m1_F_h_used", (0.4, 0.6))
    _put(lay, row, "rx_slave_x_meas", (0.01, 0.0))
    _put(lay, row, "rx_m1_x_meas", (0.0, 0.02))
    m2.tick(0, row, 1.0)
    r = 0.3 * np.array([2.0, -1.0]) + 0.7 * np.array([0.4, 0.6])        # master 2: (1 - alpha) F_e + alpha F_h1
    assert row[lay["r"]] == pytest.approx(r)
    assert row[lay["F_cmd"]] == pytest.approx(-r)                       # rendered against the hand
    assert row[lay["x_des"]] == pytest.approx((0.3 * 0.01, 0.7 * 0.02))  # eq. 6
    assert dev.cmd == pytest.approx(-r)

    cfg, s, rob, row = _node(paper, "direct", "slave")
    lay = s.layout
    _put(lay, row, "rx_m1_x_meas", (0.01, 0.02))
    _put(lay, row, "rx_m1_xd_meas", (0.1, 0.0))
    _put(lay, row, "rx_m2_x_meas", (-0.01, 0.0))
    _put(lay, row, "rx_m2_xd_meas", (0.0, 0.2))
    _put(lay, row, "rx_m1_F_h_used", (1.0, 0.0))
    s.tick(0, row, 1.0)
    x_ref = 0.7 * np.array([0.01, 0.02]) + 0.3 * np.array([-0.01, 0.0])
    v_ref = 0.7 * np.array([0.1, 0.0]) + 0.3 * np.array([0.0, 0.2])
    F_s = 1000.0 * x_ref + 60.0 * v_ref                                  # the slave at home, at rest
    assert row[lay["x_ref"]] == pytest.approx(x_ref) and row[lay["x_sd"]] == pytest.approx(x_ref)
    assert row[lay["F_s"]] == pytest.approx(F_s)
    J = s.arm.terms(s.arm.q_home, np.zeros(2)).J
    assert row[lay["tau"]] == pytest.approx(J.T @ F_s, rel=1e-9)        # tau = J^T F_s (h = 0 at rest)
    assert row[lay["F_ed"]] == pytest.approx((0.7, 0.0))                 # eq. 9


def test_wave_kernels_by_hand():
    b = 8.0                                              # sqrt(2b) = 4
    assert master_end(b, 0.5, 1.0) == pytest.approx(((8 * 0.5 + 4 * 1.0) / 2, 4 * 0.5 / 2))
    assert far_end(b, 0.5, 1.0) == pytest.approx(((8 * 0.5 - 4 * 1.0) / 2, -4 * 0.5 / 2))
    # the junction: w = (0.5, 0.5), u = (1, 0), K = 100, B = 10, Ts = 0.01, slave at rest at x_w = 0
    v_w, x_w, F_s, v1, v2 = junction_axis(b, 0.5, 0.5, 1.0, 0.0, 100.0, 10.0, 0.01, 0.0, 0.0, 0.0)
    assert v_w == pytest.approx(4 * 0.5 / (8 + 0.5 * 11))
    assert x_w == pytest.approx(0.01 * v_w) and F_s == pytest.approx(11 * v_w)
    assert (v1, v2) == pytest.approx((0.5 * 0.5 * F_s - 1.0, 0.5 * 0.5 * F_s))
    # lossless junction: the two far ends' power adds up to the PD's, F_s v_w
    xd1, xd2 = (4 * 1.0 - 0.5 * F_s) / b, (4 * 0.0 - 0.5 * F_s) / b
    assert 0.5 * F_s * xd1 + 0.5 * F_s * xd2 == pytest.approx(F_s * v_w)
    assert power(v1, 0.0, 1.0, 0.0) == pytest.approx(-0.5 * F_s * xd1)   # (v^2 - u^2)/2 into the line


def test_wave_tick_by_hand(paper):
    for name, far in (("m1", False), ("m2", True)):
        cfg, m, dev, row = _node(paper, "wave", name, "schemes.wave.b=8", "schemes.wave.b_masters=2")
        lay, other = m.layout, m.other
        dev.obs[OBS_XD:OBS_XD + 2] = (0.5, -0.25)
        _put(lay, row, f"rx_slave_wave_{name}", (1.0, 0.0))
        _put(lay, row, f"rx_{other}_wave_o", (0.0, 2.0))
        _put(lay, row, "rx_slave_seq", 1)
        _put(lay, row, f"rx_{other}_seq", 1)
        m.tick(0, row, 1.0)
        xd = np.array([0.5, -0.25])
        F_ws = (8 * xd + 4 * np.array([1.0, 0.0])) / 2
        F_wo = (2 * xd + (-1 if far else 1) * 2 * np.array([0.0, 2.0])) / 2   # sqrt(2 b3) = 2
        assert row[lay["F_w_s"]] == pytest.approx(F_ws) and row[lay["F_w_o"]] == pytest.approx(F_wo)
        assert row[lay["F_cmd"]] == pytest.approx(-(F_ws + F_wo))
        assert row[lay["wave_s"]] == pytest.approx(4 * xd / 2)
        assert row[lay["wave_o"]] == pytest.approx((-1 if far else 1) * 2 * xd / 2)
        assert row[lay["E_s"]] == pytest.approx(0.01 * 0.5 * (np.sum((4 * xd / 2) ** 2) - 1.0))
        m.tick(10_000_000, row, 1.0)           # no newer message: each wave sample is used once
        assert row[lay["F_cmd"]] == pytest.approx(-(8 + 2) * xd / 2)


def test_tdpa_kernels_by_hand():
    Ts = 0.01
    # impedance type: output 0.5 Ts = 0.005 J against 0.001 J received: W = -0.004
    f0, f1, beta = impedance_pc(1.0, 0.0, -0.5, 0.0, 0.001, 0.0, Ts, True)
    assert beta == pytest.approx(0.004 / (Ts * 0.25)) and (f0, f1) == pytest.approx((1.0 - 1.6 * 0.5, 0.0))
    assert -(f0 * -0.5) * Ts == pytest.approx(0.001)                    # now exactly what was received
    assert impedance_pc(1.0, 0.0, -0.5, 0.0, 0.01, 0.0, Ts, True) == (1.0, 0.0, 0.0)     # W >= 0: untouched
    assert impedance_pc(1.0, 0.0, -0.5, 0.0, 0.0, 0.0, Ts, False) == (1.0, 0.0, 0.0)     # controller off
    # admittance type: the end outputs f . v = 2 * 0.3 * Ts = 0.006 J against 0.002 J: W = -0.004
    v0, v1, gam = admittance_pc(2.0, 0.0, 0.3, 0.1, 0.002, 0.0, Ts, True)
    assert gam == pytest.approx(0.004 / (Ts * 4.0)) and (v0, v1) == pytest.approx((0.3 - 0.1 * 2.0, 0.1))
    e = np.zeros(2)
    book(0.5, Ts, e), book(-0.25, Ts, e)
    assert e == pytest.approx((0.005, 0.0025))


def test_tdpa_tick_by_hand(paper):
    cfg, m1, dev, row = _node(paper, "tdpa", "m1", "alpha=0.5")
    lay = m1.layout
    dev.obs[OBS_XD:OBS_XD + 2] = (-0.5, 0.0)
    _put(lay, row, "rx_slave_F_e_used", (2.0, 0.0))          # effort 0.5 * F_e = (1, 0) on d1
    _put(lay, row, "rx_slave_E_in_m1", 0.001)
    m1.tick(0, row, 1.0)
    assert row[lay["F_cmd"]] == pytest.approx((-0.2, 0.0))    # f' = f + beta v, beta = 1.6
    assert row[lay["F_pc"]] == pytest.approx((-0.8, 0.0))
    assert row[lay["E_out_s"]] == pytest.approx(0.001) and row[lay["E_in_s"]] == 0.0
    assert row[lay["E_pc_s"]] == pytest.approx(1.6 * 0.25 * 0.01)
    assert row[lay["r"]] == pytest.approx((1.0, 0.0))          # the objective, before the controller


HARD = ["env.K_e=3000", "timing.duration=120", "output.figures=false"]


@pytest.mark.parametrize("scheme", ["wave", "tdpa"])
def test_channels_stay_passive_against_a_hard_environment(paper, scheme):
    """Experiment 3's delays (0.4, 0.2, 0.5 s) against K_e = 3000 N/m for 120 s: every
    channel's energy balance stays >= 0 at every tick (to 1e-9 J: the rounding of sums of
    12 000 terms below 1 J each is ~1e-13 J), where the paper's and the direct scheme leave
    their linear range. With TDPA's controllers off, the same channels generate energy."""
    from dualtele.analysis.energy import channel_balance, dissipated
    r = run(paper("exp3_hard", f"scheme={scheme}", *HARD))
    assert r.metrics["within_limits"], r.metrics["diverged"]
    bal = channel_balance(r.data, scheme)
    assert set(bal) == {"d1", "d2", "d3"}
    for ch, b in bal.items():
        assert b.min() >= -1e-9, f"{ch}: balance down to {b.min():.3g} J"
    assert max(float(np.max(np.abs(b))) for b in bal.values()) > 1e-8      # energy did flow
    if scheme == "tdpa":
        assert sum(dissipated(r.data, scheme).values()) > 1e-3                 # the controllers worked
        off = run(paper("exp3_hard", "scheme=tdpa", "schemes.tdpa.control=false", *HARD))
        assert min(b.min() for b in channel_balance(off.data, "tdpa").values()) < -1.0
    for other in ("paper", "direct"):
        assert not run(paper("exp3_hard", f"scheme={other}", *HARD)).metrics["within_limits"]


LOSSY = ["network.all.delay.jitter=0.01", "network.all.loss.p=0.05", "network.all.duplicate=0.01",
         "network.all.ordering=udp-like"]


@pytest.mark.parametrize("scheme", ["wave", "tdpa"])
def test_channels_stay_passive_over_a_lossy_jittery_network(paper, scheme):
    """The same hard environment for 60 s over channel models (network/): 10 ms of jitter on
    the configured delays, 5 % loss, 1 % duplicates, datagram ordering (a late message is
    overtaken and dropped). A wave sample is used once (a tick without a newer message sees a
    zero wave) and TDPA's observers compare with the newest input energy received, which only
    grows, so every channel's balance stays >= 0 (to 1e-9 J, as above) while the impairments
    really happened."""
    from dualtele.analysis.energy import channel_balance
    r = run(paper("exp3_hard", f"scheme={scheme}", *HARD[:1], "timing.duration=60", "output.figures=false", *LOSSY))
    assert r.metrics["within_limits"], r.metrics["diverged"]
    for name, c in r.metrics["channels"].items():
        assert c["received"] - c["accepted"] > 0.2 * c["received"], name        # lost, duplicated, overtaken
        assert c["drops"].get("duplicate", 0) > 0 and c["drops"].get("reordered", 0) > 0, name
    bal = channel_balance(r.data, scheme)
    for ch, b in bal.items():
        assert b.min() >= -1e-9, f"{ch}: balance down to {b.min():.3g} J"
    assert max(float(np.max(np.abs(b))) for b in bal.values()) > 1e-4      # energy did flow


def test_direct_diverges_at_the_papers_delays(paper):
    """Experiment 1 (0.4 s on every channel) for 200 s: the direct scheme's oscillation grows
    until the masters' force limit holds it (saturated beyond limits.saturation), while the
    paper's scheme stays inside every limit; without delay the direct scheme does too."""
    long = ["timing.duration=200", "output.figures=false"]
    d = run(paper("exp1", "scheme=direct", *long)).metrics
    assert not d["within_limits"] and "saturated" in d["diverged"]
    assert run(paper("exp1", *long)).metrics["within_limits"]
    assert run(paper("exp1", "scheme=direct", "delays.d1=0", "delays.d2=0", "delays.d3=0", *long)).metrics["within_limits"]


def test_compare_writes_table_figures_and_json(tmp_path, paper):
    from dualtele.analysis.compare import compare
    cfg = paper("exp1", "timing.duration=3", "limits.warmup=0.5")
    s = compare(cfg, "exp1.yaml", ("paper", "tdpa"), tmp_path / "cmp", workers=2, progress=False,
                free_response=False)
    out = tmp_path / "cmp"
    j = json.loads((out / "compare.json").read_text())
    assert j["schemes"] == ["paper", "tdpa"] and set(j["results"]) == {"paper", "tdpa"}
    for sc in ("paper", "tdpa"):
        res = j["results"][sc]
        assert set(res["nrmse"]) == {"x_s", "x_m1", "x_m2", "F_h1", "F_h2", "F_e"}
        assert (out / sc / "metrics.json").is_file()                  # a full run folder per scheme
    assert "dissipated_J" in j["results"]["tdpa"] and "dissipated_J" not in j["results"]["paper"]
    # the paper's entry is the plain run's
    plain = run(cfg).metrics
    assert j["results"]["paper"]["nrmse"]["x_s"] == pytest.approx(plain["objectives"]["x_s"]["nrmse"], rel=1e-12)
    assert sorted(p.name for p in out.glob("*.png")) == sorted(f"{o}.png" for o in j["results"]["paper"]["nrmse"])
    table = (out / "compare.md").read_text()
    assert table.count("\n| paper |") == 1 and table.count("\n| tdpa |") == 1
    assert s["table_markdown"] in table


def test_sweep_over_schemes(tmp_path, paper):
    """`--vary scheme=...` with `d` (all three delays): one row per point, each run under its scheme."""
    from dualtele.analysis.backends import make_backend
    from dualtele.analysis.grid import parse_vary
    from dualtele.analysis.sweep import Sweep
    from dualtele.config import base_dir_of, to_plain
    cfg = paper("exp1", "timing.duration=2", "limits.warmup=0.5")
    axes = [parse_vary("scheme=paper,wave"), parse_vary("d=0.1")]
    assert axes[1].keys == ("delays.d1", "delays.d2", "delays.d3")
    sw = Sweep(to_plain(cfg), axes, tmp_path / "sw", "exp1.yaml", base_dir_of(cfg), False)
    summary = sw.run(progress=False, backend=make_backend(None, 1))
    assert summary["points"] == 2 and not summary["failed"]
    import csv
    rows = {r["scheme"]: r for r in csv.DictReader(open(tmp_path / "sw" / "sweep.csv"))}
    assert set(rows) == {"paper", "wave"}
    assert rows["paper"]["max_abs_S"] not in ("", None) and rows["wave"]["max_abs_S"] == ""
    assert math.isfinite(float(rows["wave"]["nrmse_x_s"]))


def _irregular_ticks(data: dict) -> int:
    """Ticks at which a node's newest message from a peer did not advance by exactly one
    (after the first): a late or lost delivery, which the lock-step runner never has."""
    n = 0
    for cols in data.values():
        for c in (k for k in cols if k.startswith("rx_") and k.endswith("_seq")):
            seq = np.asarray(cols[c])
            d = np.diff(seq[seq > 0])
            n += int(np.sum(d != 1))
    return n


@pytest.mark.multiprocess
@pytest.mark.timeout(200)
def test_wave_scheme_in_three_processes(tmp_path):
    """The three-process runtime runs a baseline scheme unchanged: the smoke config under the
    wave scheme over real Zenoh. No message is refused (the wave payloads and kinds match on
    every channel), waves flow, and every channel's energy balance read back from the files
    stays >= 0, which must hold however the host delays messages (a late wave is seen as zero,
    a skipped one is lost: both passive). Where every message came at its tick, as in the
    lock-step runner, the slave's x and F_e agree with it within 5 % NRMSE; a wave sample late
    by a tick changes the run by design, so a disturbed run is repeated once and, if disturbed
    again, judged on the passivity facts alone."""
    from dualtele.analysis.energy import channel_balance
    from dualtele.config import load_config
    from dualtele.io.timeseries import read_timeseries, vec
    from dualtele.runtime.report import nrmse_between
    from mp_helpers import SMOKE, nodes, read_stats, transport_overrides
    over = ["scheme=wave", "output.figures=false"]
    ls = run(load_config(SMOKE, over))
    for attempt in (1, 2):
        out = tmp_path / f"run{attempt}"
        with nodes(out, transport_overrides(f"wave{attempt}") + over) as la:
            la.start_all()
            codes = la.wait(timeout=80)
            log = "\n".join(la.log)
        assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
        stats = read_stats(out)
        for n, st in stats.items():
            for ch, c in st["channels"].items():
                assert c["drops"] == {} and c["accepted"] > 300, (ch, c)
        data = {n: read_timeseries(out / f"{n}.csv") for n in NODES}
        assert np.max(np.abs(data["m1"]["wave_s_x"])) > 0
        for ch, b in channel_balance(data, "wave").items():
            assert b.min() >= -1e-9, ch
        irregular = _irregular_ticks(data) + sum(stats[n]["safety"]["episodes"] for n in stats)
        if not irregular:
            break
        print(f"attempt {attempt}: {irregular} late or skipped deliveries (host stalls)")
    if not irregular:
        for name in ("x", "F_e"):
            e = nrmse_between(vec(data["slave"], name), vec(ls.data["slave"], name))
            assert e is not None and e <= 0.05, (name, e)

def test_baselines_take_no_delay(paper):
    """No baseline node's parameters depend on the delays (the channel sees them, no law does)."""
    for scheme in BASELINES:
        _, a = build_nodes(paper("exp1", f"scheme={scheme}", "delays.d1=0", "delays.d2=0", "delays.d3=0"))
        _, b = build_nodes(paper("exp1", f"scheme={scheme}", "delays.d1=0.4", "delays.d2=0.9", "delays.d3=0.2"))
        for n in NODES:
            assert np.array_equal(a[n].P, b[n].P) and np.array_equal(a[n].ix, b[n].ix), (scheme, n)


def test_docs_schemes_lists_the_baselines_columns():
    from conftest import ROOT
    from dualtele.topology import outputs_markdown
    doc = (ROOT / "docs" / "schemes.md").read_text()
    for scheme in BASELINES:
        assert outputs_markdown(scheme).strip() in doc, f"regenerate docs/schemes.md's {scheme} columns"
