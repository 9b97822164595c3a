"""`dualtele report` of a three-process run under every control scheme (docs/schemes.md).

The three node processes record the same columns as the lock-step runner (io/timeseries.py's
`Columns.of(node, scheme)`), so a lock-step run's CSVs and config.yaml, with the nodes'
stats files and logs beside them, are the folder `launch` hands to its report: the report
reads the CSVs back (only the columns it needs) and draws the figures from them. A baseline's
figure used to ask for its tracking error e, which the report had not read (KeyError: 'e_x',
no metrics.json)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import matplotlib.figure
import pytest
import yaml
from click.testing import CliRunner

from dualtele.cli import cli
from dualtele.config import load_config
from dualtele.io.panels import figure_columns, third_panel
from dualtele.io.timeseries import Columns
from dualtele.runtime.lockstep import run
from dualtele.schemes import registry
from dualtele.topology import NODES

SCHEMES = registry.builtin_names()

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml"


def three_process_folder(tmp_path: Path, scheme: str, stats_of=NODES) -> Path:
    """A run folder as `launch` leaves it before its report: config.yaml, each node's CSV,
    log and (for the nodes in `stats_of`) stats; no metrics.json, columns.json or figures."""
    cfg = load_config(SMOKE, [f"scheme={scheme}", "timing.duration=1.0", "limits.warmup=0.3"])
    out = tmp_path / scheme
    run(cfg, out_dir=out, progress=False)
    for f in ("metrics.json", "columns.json", "channels.json"):
        (out / f).unlink(missing_ok=True)
    shutil.rmtree(out / "figures", ignore_errors=True)
    ticks = cfg.timing.n_ticks + 1
    for n in NODES:
        (out / f"{n}.log").write_text(f"{n}: finished\n")
        if n in stats_of:
            (out / f"{n}.stats.json").write_text(json.dumps({
                "node": n, "columns": Columns.of(n, scheme).schema(), "config_hash": cfg.hash(),
                "experiment_hash": "same", "ticks": ticks, "ticks_planned": ticks, "t_end_s": cfg.timing.duration,
                "diverged": None, "stop": None, "channels": {},
                "timing": {"period_error_s": {"p50": 1e-4, "p99": 1e-3, "max": 2e-3}, "deadline_misses": 0},
                "exit": {"code": 0, "message": f"{n}: finished"}}))
    return out


@pytest.fixture
def ylabels(monkeypatch):
    """The y labels of every figure saved, per file name."""
    seen: dict[str, list[str]] = {}
    save = matplotlib.figure.Figure.savefig

    def spy(self, fname, *a, **kw):
        seen[Path(fname).name] = [ax.get_ylabel() for ax in self.axes]
        return save(self, fname, *a, **kw)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    return seen


@pytest.mark.timeout(300)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_report_of_a_three_process_run_under_every_scheme(tmp_path, scheme, ylabels):
    out = three_process_folder(tmp_path, scheme)
    r = CliRunner().invoke(cli, ["report", str(out)])
    assert r.exit_code == 0, (r.output, r.exception)
    m = json.loads((out / "metrics.json").read_text())
    assert m["runner"]["kind"] == "realtime" and m["runner"]["complete"] is True
    assert (out / "figures" / "teleoperation.png").stat().st_size > 0
    third = ylabels["teleoperation.png"][4:6]            # the third row of the 3 x 2 grid
    if scheme == "paper":
        assert third == ["sliding variable S x [m/s]", "sliding variable S y [m/s]"]
        assert m["sliding"]["max_abs_S"] > 0
    else:                                                # a baseline records no S: its tracking error
        assert third == ["tracking error e x [m]", "tracking error e y [m]"]
        assert m["sliding"]["max_abs_S"] is None


def test_the_third_panel_plots_a_signal_each_scheme_records():
    for scheme in SCHEMES:
        names = set(Columns.of("slave", scheme).names)
        assert {f"{third_panel(scheme).signal}_{a}" for a in "xy"} <= names, scheme
        for n in NODES:
            assert figure_columns(scheme)[n] <= set(Columns.of(n, scheme).names), (scheme, n)
    assert third_panel("paper").signal == "S" and third_panel("wave").signal == "e"


def test_a_missing_nodes_columns_follow_the_runs_scheme(tmp_path):
    """A node without stats (killed): columns.json gives it the layout of the run's scheme."""
    out = three_process_folder(tmp_path, "wave", stats_of=("m1", "slave"))
    r = CliRunner().invoke(cli, ["report", str(out)])
    assert r.exit_code == 0 and "INCOMPLETE (no m2.stats.json)" in r.output, r.output
    cols = json.loads((out / "columns.json").read_text())
    assert cols["m2"] == Columns.of("m2", "wave").schema() != Columns.of("m2", "paper").schema()
    assert (out / "metrics.json").is_file() and (out / "figures" / "teleoperation.png").is_file()


def test_a_run_whose_scheme_file_is_gone_reports_one_message(tmp_path):
    """A run folder from another machine names a scheme file that is not here: `report` says
    so (exit 2, one message naming the file) and writes nothing."""
    out = three_process_folder(tmp_path, "direct")
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    cfg["scheme"] = str(tmp_path / "elsewhere" / "mine.py")
    (out / "config.yaml").write_text(yaml.safe_dump(cfg))
    r = CliRunner().invoke(cli, ["report", str(out)])
    assert r.exit_code == 2, (r.output, r.exception)
    assert "the run's scheme cannot be loaded here" in r.output and "mine.py: no such file" in r.output, r.output
    assert not (out / "metrics.json").exists()
