"""What the viewer is told to show, read back from the saved recordings: the views of the
paper-style layout (the same blueprint in every node's file), the time panel on `t`, the
series' names, colours and default visibility, and the axis ranges.

The real viewer opening these files is tests/test_viewer.py; `dualtele view` launching and
stopping the viewer binary is tested here (its web mode needs no graphics).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_rerun import COLUMNS, logged_paths, read_rrd, short_cfg

from dualtele.io.timeseries import read_timeseries
from dualtele.runtime.lockstep import run as run_lockstep
from dualtele.viz.blueprint import (DARK_BACKGROUND, X_MARGIN, contrast, delay_range, fitted_ranges,
                                    hidden_by_default, labelled_range, viewer_colour, views)
from dualtele.viz.rerun_log import NODES, make_logger, node_series


def view_table(bp: dict) -> dict[str, dict]:
    """view name -> {"query": [...], "ScalarAxis:range": ..., ...} of one blueprint."""
    out = {}
    for path, comps in bp.items():
        if path.startswith("/view/") and "ViewBlueprint:display_name" in comps:
            props = {}
            for sub, c in bp.items():
                if sub.startswith(path + "/"):
                    props.update(c)
            out[comps["ViewBlueprint:display_name"][0]] = props
    return out


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bp")
    cfg = short_cfg(mode="save")
    cfg = cfg.model_copy(update={"timing": cfg.timing.model_copy(update={"duration": 0.3})})
    run_lockstep(cfg, out, observers=[make_logger(cfg, out)])
    return cfg, out


def test_every_file_carries_the_paper_layout(lockstep_run):
    """Each node's .rrd holds the same blueprint: the time panel on `t`, the views of Figs. 3-5
    (no loop-period view in lock-step), every view's entities logged and every logged entity in
    a view; the time axes run past the end (room for the legends, right-hand corners); the delay
    view has a fixed range from 0 to above the configured delays."""
    cfg, out = lockstep_run
    bps = [read_rrd(out / f"{n}.rrd")[1] for n in NODES]
    assert all(len(b) == 1 for b in bps) and bps[0] == bps[1] == bps[2]
    bp = bps[0][0]
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == ["t"]
    table = view_table(bp)
    assert set(table) == {v.name for v in views(lockstep=True)}
    assert "loop period [s]" not in table and {"forces x [N]", "desired forces y [N]"} <= set(table)
    logged = {p for n in NODES for p in logged_paths(n)}
    assert not any(p.endswith("/timing/period") for p in logged), "lock-step logs no loop period"

    def matches(q, e):
        q = q.lstrip("/")
        return e == q or (q.endswith("/**") and e.startswith(q[:-2]))
    queries = [q for v in table.values() for q in v["ViewContents:query"]]
    assert all(any(matches(q, e) for e in logged) for q in queries), "a view query matches nothing"
    assert all(any(matches(q, e) for q in queries) for e in logged), "a logged entity is in no view"
    for name, props in table.items():
        (rng,) = props["TimeAxis:view_range"]
        margin = (rng["end"] * 1e-9) / cfg.timing.duration - 1
        assert rng["start"] == 0 and margin >= X_MARGIN - 1e-9, name
        assert props["PlotLegend:corner"] in ([2], [4]), name         # RightTop / RightBottom
    lo, hi = table["channel delays [s]"]["ScalarAxis:range"][0]
    assert (lo, hi) == delay_range(cfg)
    assert lo == 0 and hi > max(cfg.delays.d1, cfg.delays.d2, cfg.delays.d3) + 0.04


def test_series_styles_readable_on_the_dark_theme(lockstep_run):
    """One static style per entity: the legend name of node_series, the PNG figures' colour
    unless it would vanish on the viewer's dark background (x_sd is black there), contrast at
    least 3:1 against that background (WCAG's figure for graphics), and the Kalman estimates
    listed but hidden until clicked (they lie on the measured forces)."""
    from matplotlib.colors import to_hex
    from rerun.chunk import RrdReader

    from dualtele.io.figures import COLOURS
    _, out = lockstep_run
    styles = {}
    for nd in NODES:
        for ch in RrdReader(str(out / f"{nd}.rrd")).stream():
            b = ch.to_record_batch()
            if "SeriesLines:names" in b.schema.names:
                e = str(ch.entity_path).lstrip("/")
                assert ch.is_static and e not in styles
                vis = b.column("SeriesLines:visible_series").to_pylist()[0] \
                    if "SeriesLines:visible_series" in b.schema.names else None
                styles[e] = (b.column("SeriesLines:names").to_pylist()[0][0],
                             b.column("SeriesLines:colors").to_pylist()[0][0], vis)
    series = {s.path: s for nd in NODES for s in node_series(nd, COLUMNS[nd]) if s.path in logged_paths(nd)}
    assert set(styles) == set(series)
    for e, (name, rgba, vis) in styles.items():
        s = series[e]
        assert name == s.label
        got = "#%02x%02x%02x" % tuple((rgba >> sh) & 0xFF for sh in (24, 16, 8))
        assert got == to_hex(viewer_colour(s.colour)), e
        assert contrast(got, DARK_BACKGROUND) >= 3.0, (e, got)
        if s.colour != "x_sd":
            assert got == to_hex(COLOURS[s.colour]), "the PNG's colour where it is readable"
        assert (vis == [False]) == hidden_by_default(e), e
    assert {e for e, v in styles.items() if v[2] == [False]} == \
        {f"{n}/{sig}/{ax}" for n, sig in (("m1", "F_h_hat"), ("m2", "F_h_hat"), ("slave", "F_e_hat"))
         for ax in "xy"}
    assert contrast(COLOURS["x_sd"], DARK_BACKGROUND) < 1.5, "the PNG's x_sd would be invisible"
    assert styles["m1/x/x"][0] == styles["m1/x/y"][0] == "x_m1"


def labelled_ticks(lo: float, hi: float, edge: float = 0.06) -> list[float]:
    step = 10.0 ** math.floor(math.log10(hi - lo))
    m = edge * (hi - lo)
    return [k * step for k in range(math.ceil((lo + m) / step - 1e-9), math.floor((hi - m) / step + 1e-9) + 1)]


def test_labelled_range_holds_the_data_and_two_labelled_ticks():
    """The viewer labels only ticks at multiples of the range's decade: a fitted range holds the
    data and at least two such ticks away from its edges, and wastes at most what reaching one
    more tick costs (the data keep at least 40 % of the height: one decade step on a span of at
    least one step, plus padding)."""
    rng = np.random.default_rng(3)
    cases = [(-0.0085, 0.0085), (-0.186, 1.013), (0.4, 0.4), (0.0, 0.0), (3.2, 3.3), (-1e-9, 1e-9)]
    for _ in range(2000):
        c, w = rng.normal() * 10.0 ** rng.uniform(-4, 2), 10.0 ** rng.uniform(-5, 2)
        cases.append((c - w * rng.uniform(0, 1), c + w * rng.uniform(0, 1)))
    for a, b in cases:
        lo, hi = labelled_range(a, b)
        assert lo <= a and hi >= b, (a, b, lo, hi)
        assert len(labelled_ticks(lo, hi)) >= 2, (a, b, lo, hi)
        if b > a:
            assert (b - a) / (hi - lo) >= 0.4, (a, b, lo, hi)
    assert labelled_ticks(*labelled_range(-0.0085, 0.0085)) == [0.0, 0.01]


def test_fitted_ranges_hold_every_curve(lockstep_run):
    """`dualtele view` fits each view to its curves, hidden estimates included."""
    _, out = lockstep_run
    ranges = fitted_ranges(out)
    data = {n: read_timeseries(out / f"{n}.csv") for n in NODES}
    assert "channel delays [s]" not in ranges          # fixed from the config instead
    for v in views(lockstep=True):
        if v.kind == "delays":
            continue
        lo, hi = ranges[v.name]
        for path in v.contents:
            node, sig, ax = path.strip("/").split("/")
            x = data[node][f"{sig}_{ax}"]
            assert lo <= x.min() and x.max() <= hi, (v.name, path)


# ---------------------------------------------------------------- dualtele view
def _dualtele():
    exe = Path(sys.executable).parent / "dualtele"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "dualtele.cli"]


def test_view_command_runs_the_binary_on_loopback(lockstep_run):
    _, out = lockstep_run
    for extra in ([], ["--web"]):
        r = subprocess.run([*_dualtele(), "view", str(out), *extra, "--print-command"], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        cmd = r.stdout.split()
        assert Path(cmd[0]).name == "rerun" and "rerun_cli" in cmd[0], "the viewer binary, not the wrapper"
        assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
        assert cmd[-3:] == [str((out / f"{n}.rrd").resolve()) for n in NODES]


@pytest.mark.timeout(120)
def test_view_web_binds_loopback_and_stopping_it_stops_the_viewer(lockstep_run):
    """`dualtele view --web`: the web and gRPC servers listen on 127.0.0.1 only, and ending the
    command (SIGTERM, as a terminal's hang-up or a process manager would) ends the viewer binary."""
    import psutil

    from dualtele.transport.ports import free_base_port, port_free
    _, out = lockstep_run
    web = free_base_port(1)
    p = subprocess.Popen([*_dualtele(), "view", str(out), "--web", "--port", str(web)], stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    viewer_pids: list[int] = []
    try:
        end, listening = time.monotonic() + 60, []
        while time.monotonic() < end and p.poll() is None:
            kids = psutil.Process(p.pid).children(recursive=True)
            listening = [c for k in kids for c in _listening(k)]
            if len(listening) >= 2:
                break
            time.sleep(0.3)
        assert p.poll() is None, p.stdout.read().decode(errors="replace")[-2000:]
        assert {a.port for a in listening} >= {web}, listening
        assert {a.ip for a in listening} == {"127.0.0.1"}, listening
        viewer_pids = [k.pid for k in kids]
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=30)
        time.sleep(0.5)
        alive = [q for q in viewer_pids if psutil.pid_exists(q) and psutil.Process(q).status() != psutil.STATUS_ZOMBIE]
        assert not alive, "the viewer binary outlived `dualtele view`"
        assert all(port_free(a.port) for a in listening)
    finally:
        for q in [p.pid, *viewer_pids]:
            try:
                os.kill(q, signal.SIGKILL)
            except ProcessLookupError:
                pass
        p.wait(timeout=10)


def _listening(proc) -> list:
    import psutil
    try:
        return [c.laddr for c in proc.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return []


def test_delay_view_holds_the_channel_models_delays():
    """The delay view's fixed range comes from the channel models too: a jittery link's
    delays (wifi.yaml: 30 ms + pareto-normal jitter; the same with a 0.3 s base and 50 ms
    normal jitter, far beyond its `delays`) and a drifting trace's (intercontinental.yaml, a
    CSV trace up to ~105 ms) stay in view. The delays are measured
    as the node's Rerun logger derives them, from the received sequence numbers of a short
    lock-step run; at least 99 % of the ticks lie in range (a lost message's age grows past a
    jitter tail, and the view clips those on purpose)."""
    from dualtele.config import load_config
    from dualtele.runtime.lockstep import run
    from dualtele.topology import peers
    root = Path(__file__).resolve().parents[1] / "configs" / "network"
    cases = (("wifi.yaml", ["timing.duration=6"]),                          # 30 ms + jitter
             ("wifi.yaml", ["timing.duration=6", "network.all.delay.base=0.3", "network.all.delay.jitter=0.05",
                            "network.all.delay.distribution=normal"]),  # far beyond `delays`
             ("intercontinental.yaml", ["timing.duration=60"]))
    for name, over in cases:
        cfg = load_config(root / name, over + ["output.figures=false"])
        lo, hi = delay_range(cfg)
        res = run(cfg)
        for n in NODES:
            d = res.data[n]
            for p in peers(n):
                seq = np.asarray(d[f"rx_{p}_seq"])
                age = (np.asarray(d["t"]) - (seq - 1.0) * cfg.timing.Ts)[seq > 0]
                inside = np.mean((age >= lo) & (age <= hi))
                assert inside >= 0.99, (name, n, p, inside, float(age.max()), hi)
        plain = cfg.model_copy(update={"network": type(cfg.network)()})      # `delays` alone
        assert hi > delay_range(plain)[1], name           # the models' delays widened the view
