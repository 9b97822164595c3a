"""The saved recordings in the real Rerun viewer, as a person running `dualtele view` sees them.

A lock-step run of the paper's first experiment and a three-process run are each opened in a
fresh headless viewer (software Vulkan: Debian's mesa-vulkan-drivers, lavapipe), once with each
node's file first. The viewer's own state is read back: one recording, on the timeline `t`,
every view of the blueprint present and without a warning, the whole experiment time loaded,
the y ranges fitted. Then the viewer paints: the whole window is saved into the test's folder,
and every view is captured on its own and must show its curves over the whole time range.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import require
from test_rerun import COLUMNS, logged_paths

from dualtele.io.timeseries import read_timeseries
from dualtele.transport.ports import free_base_port
from dualtele.viz.blueprint import (DARK_BACKGROUND, X_MARGIN, X_MARGIN_NARROW, hidden_by_default, rgb,
                                    viewer_colour, views)
from dualtele.viz.rerun_log import NODES, node_series
from dualtele.viz.viewer import INSTALL_HINT, end_of_run, lavapipe_icd, show_run, start_headless

ROOT = Path(__file__).resolve().parents[1]
ORDERS = [("m1", "m2", "slave"), ("slave", "m2", "m1"), ("m2", "slave", "m1")]
SIZE = (1600, 1000)
BACKGROUND = np.array(rgb(DARK_BACKGROUND))
# a pixel of a series' curve: the background blended with the series' colour, at least ALPHA of
# the colour (the lines are anti-aliased, 1.5 px wide: their cores are mostly colour), off that
# blend by at most RESIDUAL per channel. Where curves overlap their colours mix, so a column is
# painted when it holds any curve-like pixel: coloured (chroma >= 30) or light grey (x_sd, the
# time cursor) and clearly off the background; the grid is grey and dark (<= 53 of 255).
ALPHA, RESIDUAL = 0.3, 25

@pytest.fixture(autouse=True, scope="module")
def _vulkan_driver():
    """Skipped by hand, failed in CI (.ci/run installs the driver) where it is missing."""
    require(lavapipe_icd() is not None or os.environ.get("VK_ICD_FILENAMES"),
            "the headless Rerun viewer needs a software Vulkan driver", INSTALL_HINT)


def _cli(*args, timeout=240):
    exe = Path(sys.executable).parent / "dualtele"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "dualtele.cli"]
    r = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]


@pytest.fixture(scope="module")
def lockstep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer") / "exp1"
    _cli("run", str(ROOT / "configs" / "paper" / "exp1.yaml"), "--out", str(out), "--rerun", "save",
         "--no-progress", "--set", "timing.duration=6", "--set", "output.figures=false")
    return out


@pytest.fixture(scope="module")
def processes_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer") / "smoke"
    _cli("launch", str(ROOT / "configs" / "smoke.yaml"), "--out", str(out), "--rerun", "save",
         "--set", "timing.duration=2", "--set", f"transport.session_id=t-view-{uuid.uuid4().hex[:8]}",
         "--set", f"transport.base_port={free_base_port()}", "--set", "output.figures=false")
    return out


def view_series(query: str, lockstep: bool) -> list:
    """The logged series a view query selects."""
    q = query.strip("/")
    return [s for n in NODES for s in node_series(n, COLUMNS[n]) if s.path in logged_paths(n, "plots", lockstep)
            and (s.path == q or (q.endswith("/**") and s.path.startswith(q[:-2])))]


def curve_pixels(img: np.ndarray, colours: list, margin: float) -> tuple[int, float]:
    """(pixels of the given series' colours, fraction of pixel columns painted by a curve) in
    the band of a view's image that shows the experiment: right of the y labels, above the time
    labels (the last ~12 rows), left of the margin that holds the legend."""
    h, w = img.shape[:2]
    left, right = 0.18 * w, w * (0.06 + 0.94 / (1 + margin)) * 0.95
    band = img[: h - 16, int(left):int(right)].astype(float)
    v = band - BACKGROUND
    own = np.zeros(v.shape[:2], bool)
    for c in colours:
        d = np.asarray(c, float) - BACKGROUND
        a = (v @ d) / (d @ d)
        own |= (a >= ALPHA) & (np.abs(v - a[..., None] * d).max(axis=2) <= RESIDUAL)
    chroma = band.max(axis=2) - band.min(axis=2)
    painted = (np.abs(v).max(axis=2) > 60) & ((chroma >= 30) | (band.min(axis=2) >= 150))
    return int(own.sum()), float(painted.any(axis=0).mean())


def check_in_viewer(run_dir: Path, order: tuple, lockstep: bool, shots: Path) -> None:
    from PIL import Image
    specs = {v.name: v for v in views(lockstep)}
    csv = {n: read_timeseries(run_dir / f"{n}.csv")["t"] for n in NODES}
    with start_headless([run_dir / f"{n}.rrd" for n in order], size=SIZE) as vp:
        client = vp.client()
        st, fitted = show_run(client, run_dir)
        # one recording (the three files), on the experiment time
        assert len(st.recordings) == 1 and st.active_recording == st.recordings[0].store_id, st.recordings
        rec = st.recordings[0]
        assert rec.current_timeline == "t"
        assert client.get_blueprint().blueprint["/time_panel"]["TimePanelBlueprint"]["timeline"] == "t"
        # every view of the blueprint, none with a warning
        assert sorted(v.name for v in st.views) == sorted(specs), order
        assert all(v.visible and not v.reports for v in st.views), [(v.name, v.reports) for v in st.views]
        # the whole experiment time is there: the timeline spans the nodes' first to last row
        t = {tl.name: tl for tl in rec.timelines}["t"]
        assert t.start == pytest.approx(min(x[0] for x in csv.values()) * 1e9, abs=1e3)
        assert t.end == pytest.approx(max(x[-1] for x in csv.values()) * 1e9, abs=1e3)
        # the fitted y ranges reached the viewer
        assert set(fitted) == set(specs) - {"channel delays [s]", "loop period [s]"}
        bp = client.get_blueprint().blueprint
        ids = {v.name: v.view_id for v in st.views}
        for name, rng in fitted.items():
            got = bp[f"/view/{ids[name]}/ScalarAxis"]["ScalarAxis"]["range"]
            assert got == pytest.approx(list(rng)), name
        end_of_run(client, st)
        whole = shots / f"viewer-{'-'.join(order)}.png"
        client.save_screenshot(str(whole))
        img = np.asarray(Image.open(whole).convert("RGB"))
        assert img.shape[:2] == (SIZE[1], SIZE[0])
        for v in st.views:
            f = shots / f"view-{'-'.join(order)}-{v.name.split(' [')[0].replace(' ', '_')}.png"
            client.save_screenshot(str(f), view_id=v.view_id)
            vimg = np.asarray(Image.open(f).convert("RGB"))
            series = [s for q in specs[v.name].contents for s in view_series(q, lockstep)]
            colours = [rgb(viewer_colour(s.colour)) for s in series if not hidden_by_default(s.path)]
            margin = X_MARGIN_NARROW if specs[v.name].kind in ("delays", "period") else X_MARGIN
            pixels, covered = curve_pixels(vimg, colours, margin)
            assert pixels > 100 and covered > 0.95, (v.name, order, pixels, covered, f)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("order", ORDERS, ids=["-".join(o) for o in ORDERS])
def test_lockstep_run_in_the_viewer(lockstep_dir, order, tmp_path):
    check_in_viewer(lockstep_dir, order, lockstep=True, shots=tmp_path)


@pytest.mark.multiprocess
@pytest.mark.timeout(240)
@pytest.mark.parametrize("order", ORDERS, ids=["-".join(o) for o in ORDERS])
def test_three_process_run_in_the_viewer(processes_dir, order, tmp_path):
    check_in_viewer(processes_dir, order, lockstep=False, shots=tmp_path)
