"""Channel models in the three-process runtime: the shim applies the same model as the
lock-step runner (agreement on x_s and F_e, the released delays' distribution against the
configured one), and netem mode (network namespaces, tc netem), bounded in time and cleaned up."""

from __future__ import annotations

import json
import math
import os
import shutil

import pytest

from conftest import AS_ROOT, require
from dualtele.io.timeseries import read_timeseries, vec
from mp_helpers import ROOT, nodes, read_stats, require_netns, transport_overrides, undisturbed_run

pytestmark = pytest.mark.multiprocess

WIFI = ROOT / "configs" / "network" / "wifi.yaml"


@pytest.mark.timeout(200)
def test_jitter_and_loss_agree_with_lockstep(tmp_path):
    """configs/network/wifi.yaml (100 Hz; 30 ms + pareto-normal jitter, 1 % loss, duplicates,
    udp-like), shortened to 8 s: three processes over Zenoh against the lock-step run of the
    same config. The model is a function of (seed, seq, send stamp), so both lose, duplicate
    and delay the same messages; they differ by the transport's latency (~0.3 ms, which moves a
    release across a tick boundary for ~3 % of the messages) and host stalls. x_s and F_e agree
    within 5 % NRMSE; the released delays' distribution matches the configured one (KS)."""
    from dualtele.config import load_config
    from dualtele.runtime.lockstep import run
    from dualtele.runtime.report import nrmse_between
    over = ["timing.duration=8", "output.figures=false"]
    ls = run(load_config(WIFI, over))
    out = undisturbed_run(tmp_path, "netagree", over, WIFI)
    rt = read_timeseries(out / "slave.csv")
    for name in ("x", "F_e"):
        e = nrmse_between(vec(rt, name), vec(ls.data["slave"], name))
        print(f"wifi three-process vs lock-step NRMSE {name}: {e * 100:.3f} %")
        assert e is not None and e <= 0.05
    from dualtele.runtime.report import report, summary
    m = report(out)
    text = summary(m)
    print(text)
    assert text.count("released vs configured KS D") == 6 and json.loads((out / "metrics.json").read_text())
    for ch, c in m["channels"].items():
        net, ref = c["network"], ls.metrics["channels"][ch]["network"]
        ks = net["ks_released_vs_configured"]
        print(f"{ch}: KS D {ks['D']:.4f} (p {ks['p']:.3g}, n {ks['n']}), corrected "
              f"{net['ks_latency_corrected']['D']:.4f} (p {net['ks_latency_corrected']['p']:.3g}), lost {net['lost']} (lock-step "
              f"{ref['lost']}), reordered {net['reordered']} ({ref['reordered']}), released p50 "
              f"{net['released']['p50'] * 1e3:.2f} ms vs configured {net['configured']['p50'] * 1e3:.2f} ms")
        # the same messages lost: those the model lost are counted where they arrived; Zenoh lost none
        # of the others (else fewer arrived). A message sent near the end may be missing in one of them.
        assert abs(net["lost"] - ref["lost"]) <= 2, (ch, net["lost"], ref["lost"])
        # released delay = configured + the latency on top (transport and the sender's tick work,
        # ~0.6 ms here): the raw D (0.08-0.11 measured) depends on that latency against the jitter's
        # width; moved by the median latency, the shapes agree. The bound is the two-sample KS
        # critical value at alpha = 0.001, 1.95 sqrt((n + m) / (n m)) (0.098 for n = m = 800): on a
        # loaded host, stalls spread the latency itself (D 0.086 seen beside two busy loops, where
        # the 99 % value, 0.082, failed), while twice the jitter would be far beyond it (between
        # two normal distributions of widths 1 and 2, D = 0.16)
        kc = net["ks_latency_corrected"]
        assert kc["D"] < 1.95 * math.sqrt((kc["n"] + kc["m"]) / (kc["n"] * kc["m"])), (ch, kc)
        assert 0 <= net["released"]["p50"] - net["configured"]["p50"] < 0.003


@pytest.mark.timeout(150)
def test_netem_mode_links_between_three_namespaces(tmp_path):
    """netem mode's namespaces, one veth link per channel and the nodes' UDP links over them,
    with the shim measuring only, without the qdiscs (which the next test adds where the kernel
    has netem): every direction flows over its own link, the shim adds no delay (released =
    arrival), and the namespaces are gone afterwards."""
    require_netns()
    from dualtele.config import load_config
    from dualtele.transport.netem import Netns, link_protocol, ours
    over = transport_overrides("netemlinks") + ["timing.duration=3", "output.figures=false",
                                                 "transport.impairment=netem"]
    cfg = load_config(WIFI, over)
    assert link_protocol(cfg) == "udp"
    ns = Netns.create(cfg, qdiscs=False)
    try:
        shared, per_node = ns.endpoints(cfg)
        assert all("udp/10.250." in o for o in shared)
        with nodes(tmp_path / "run", over + shared, config=WIFI, wrap=ns.wrap()) as la:
            for n in ("slave", "m1", "m2"):
                la.start(n, per_node[n])
            codes = la.wait(timeout=60)
            log = "\n".join(la.log)
        assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
    finally:
        ns.remove()
    assert not set(ns.names.values()) & set(ours())
    st = read_stats(tmp_path / "run")
    for n, s in st.items():
        assert s["bus"]["zenoh_peers_at_start"] == 2
        for ch, c in s["channels"].items():
            assert c["accepted"] > 200, (ch, c["accepted"])
            net = c["network"]
            assert net["lost"] == 0 and net["duplicated"] == 0          # measure only: the kernel impairs
            assert net["released"]["p50"] < 0.005                       # no shim delay, no qdisc
            assert net["configured"]["p50"] > 0.02                      # the model's draws (30 ms base)
            assert "error" not in c or c["error"]["n"] == 0             # no per-message error in this mode


@pytest.mark.timeout(60)
def test_namespaces_of_a_killed_launcher_are_cleaned(tmp_path):
    """SIGKILL of the process that made the namespaces (a launcher): `dualtele netns clean`
    removes them, and kills what still ran inside."""
    import os
    import signal
    import subprocess
    import sys
    import time

    require_netns()
    from dualtele.transport.netem import ours
    from mp_helpers import run_cli
    code = ("import sys, time; from dualtele.config import load_config; from dualtele.transport.netem import Netns;"
            f"ns = Netns.create(load_config({str(WIFI)!r}), qdiscs=False); print(' '.join(ns.names.values()), flush=True);"
            "time.sleep(120)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        names = p.stdout.readline().split()
        assert len(names) == 3 and set(names) <= set(ours())
        sleeper = subprocess.Popen(["ip", "netns", "exec", names[0], "sleep", "60"])
        time.sleep(0.2)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        r = run_cli(["netns", "clean"], timeout=30)
        assert r.returncode == 0 and "removed 3" in r.stdout, r.stdout
        assert not set(names) & set(ours())
        assert sleeper.wait(timeout=10) == -signal.SIGKILL
    finally:
        if p.poll() is None:
            p.kill()
        subprocess.run([sys.executable, "-c", "from dualtele.transport.netem import clean; clean()"])


@pytest.mark.timeout(200)
def test_netem_mode_delivers_the_configured_delays(tmp_path):
    """`dualtele launch` in netem mode (the kernel's qdiscs impair the links, the shim adds
    nothing): the delivered delays match the configured model (KS against the model's own draws,
    with the configured moved by the measured latency), netem's loss rate is the configured one,
    and no namespace is left. Without root or a kernel with sch_netem: skipped, and `launch`
    refuses the mode with the reason (exit 2)."""
    from dualtele.transport.netem import ours, unavailable
    from mp_helpers import run_cli
    out = tmp_path / "run"
    args = ["launch", WIFI, "--out", out]
    for o in transport_overrides("netem") + ["timing.duration=8", "output.figures=false",
                                              "transport.impairment=netem"]:
        args += ["--set", o]
    why = unavailable()
    if why:
        r = run_cli(args, timeout=60)
        assert r.returncode == 2 and "netem cannot be used here" in r.stdout and why.split(" (")[0] in r.stdout
        # root and iproute2 .ci/run provides (a failure in CI); the kernel's netem it cannot
        require(os.geteuid() == 0, "netem mode needs root", AS_ROOT)
        require(shutil.which("ip") is not None and shutil.which("tc") is not None,
                "netem mode needs iproute2's ip and tc", "apt-get install iproute2")
        require(False, f"netem mode: {why}", None)
    before = set(ours())
    r = run_cli(args, timeout=150)
    assert r.returncode == 0, r.stdout
    assert set(ours()) <= before                  # this run's namespaces are gone
    channels = json.loads((out / "channels.json").read_text())
    for ch, c in channels.items():
        net = c["network"]
        k = net["ks_latency_corrected"]
        print(f"netem {ch}: released p50 {net['released']['p50'] * 1e3:.2f} ms, p99 "
              f"{net['released']['p99'] * 1e3:.2f} ms vs configured p50 {net['configured']['p50'] * 1e3:.2f}, "
              f"p99 {net['configured']['p99'] * 1e3:.2f}; KS D {net['ks_released_vs_configured']['D']:.3f}, "
              f"latency-corrected {k['D']:.3f} (p {k['p']:.2g}); reordered {net['reordered']}")
        assert k["D"] < 0.1, (ch, k)
        # 1 % loss in the kernel: of ~800 messages sent, the lost ones never arrive
        sent = 801
        assert c["received"] <= sent + 10 and c["received"] >= 0.95 * sent
