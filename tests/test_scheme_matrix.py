"""One matrix for every scheme: each registered control scheme through every command.

The schemes are the shipped ones (`registry.builtin_names()`: nothing here lists them) and a
test scheme from a file outside the package: examples/pp/pp.py copied into a temporary folder
under another name, wire id and config block (`pp_matrix`), with no colour of its own, loaded
by path from a config beside it (`scheme: pp_matrix.py`). The example itself,
examples/pp/pp.yaml, goes through run, launch and compare as the README's test command runs
it in CI. Each scheme goes through

1. `dualtele run` (lock-step, figures on): the slave follows its desired position x_sd;
2. `dualtele launch` (three processes over Zenoh on loopback) and its report with figures
   (a baseline's report once died with KeyError 'e_x' and no metrics.json);
3. `dualtele compare` with every scheme in one call: each listed, with results and a colour
   of its own in the figures;
4. a batched `dualtele sweep` over the schemes: a result and a free-response verdict each;
5. a replayed recorded hand (tests/data/replay): the replayed master follows the recording;
6. the Rerun blueprint: it builds, and its views name series the scheme's nodes log;
7. `stability`, `stability --sampled` and `passivity`: they model a scheme that declares a
   linear model, and refuse one that does not with exit status 2 and one line naming it.

A scheme loaded by path stays registered in the process that loaded it (and would put its
config block in every config loaded later in the session): the module restores the registry
when it is done.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from mp_helpers import run_cli, transport_overrides
from test_replay import DATA, deviation

from dualtele.cli import cli
from dualtele.config import load_config
from dualtele.io.timeseries import Columns, read_timeseries
from dualtele.runtime.lockstep import run as run_lockstep
from dualtele.schemes import registry
from dualtele.topology import NODES

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"
EXAMPLE = ROOT / "examples" / "pp" / "pp.yaml"
EXAMPLE_SCHEME = ROOT / "examples" / "pp" / "pp.py"
FILE = "file"                     # the test scheme, loaded from a file in a temporary folder
SCHEMES = (*registry.builtin_names(), FILE)
FILE_NAME, FILE_WIRE = "pp_matrix", 100

# examples/pp/pp.py -> the test scheme: another name, wire id, config block and law names, and
# no declared colour (compare gives it one of the palette's free ones)
RENAME = (('name="pp", colour="tab:orange",', f'name="{FILE_NAME}", wire={FILE_WIRE},'),
          ('"pp": PPCfg', f'"{FILE_NAME}": PPCfg'), ("cfg.schemes.pp.", f"cfg.schemes.{FILE_NAME}."),
          ('Law("pp_master"', f'Law("{FILE_NAME}_master"'), ('Law("pp_slave"', f'Law("{FILE_NAME}_slave"'))


@pytest.fixture(scope="module", autouse=True)
def _registry_restored():
    by_ref, by_name = dict(registry._BY_REF), dict(registry._BY_NAME)
    yield
    for now, before in ((registry._BY_REF, by_ref), (registry._BY_NAME, by_name)):
        now.clear()
        now.update(before)


@pytest.fixture(scope="module")
def test_scheme(tmp_path_factory) -> Path:
    """The folder holding the test scheme's file, pp_matrix.py, and its config, matrix.yaml
    (configs/smoke.yaml with `scheme: pp_matrix.py`). One folder for the module: a scheme is
    declared by one file per process."""
    d = tmp_path_factory.mktemp("scheme")
    src = EXAMPLE_SCHEME.read_text()
    for old, new in RENAME:
        assert old in src, f"examples/pp/pp.py changed: no {old!r} to rename"
        src = src.replace(old, new)
    (d / f"{FILE_NAME}.py").write_text(src)
    text = SMOKE.read_text()
    assert "\nname: smoke\n" in text
    (d / "matrix.yaml").write_text(text.replace("\nname: smoke\n", f"\nname: matrix\nscheme: {FILE_NAME}.py\n"))
    # its kernels compile here, once (a new folder is a new module: ~15 s), so that the
    # three node processes of its launch load them instead of compiling them at once
    run_lockstep(load_config(d / "matrix.yaml", ["timing.duration=0.05", "output.figures=false"]))
    return d


def config_of(scheme: str, test_scheme: Path) -> tuple[Path, list[str]]:
    """The config file and overrides that run `scheme` on the smoke task (4 s at 100 Hz)."""
    if scheme == FILE:
        return test_scheme / "matrix.yaml", []
    if scheme == "example":
        return EXAMPLE, []
    return SMOKE, [f"scheme={scheme}"]


def name_of(scheme: str) -> str:
    return {FILE: FILE_NAME, "example": "pp"}.get(scheme, scheme)


def sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def invoke(*args):
    r = CliRunner().invoke(cli, [str(a) for a in args])
    return r


def check_follows(out: Path, warmup: float) -> None:
    """After the warm-up the slave's recorded x follows the x_sd it recorded. Measured on the
    smoke task (lock-step, deterministic; max |x - x_sd| per axis over x_sd's range): direct
    and pp 1.2 %, tdpa 5.8 %, wave 9.5 %, paper 12 % (the sliding-mode law's lag behind a
    reference moving at 0.3-0.5 Hz); the slave's own range 0.87-1.09 of x_sd's. 25 % leaves a
    factor 2 over the worst; a slave that stayed at home would be off by half the range
    (50 %), and the second check, that it moved over at least half x_sd's range, fails for a
    slave that did not follow."""
    s = read_timeseries(out / "slave.csv")
    k = s["t"] >= warmup
    for a in "xy":
        rng = np.ptp(s[f"x_sd_{a}"][k])
        assert rng > 1e-3, f"x_sd_{a} barely moved ({rng:.2g} m): the task changed"
        err = np.abs(s[f"x_{a}"][k] - s[f"x_sd_{a}"][k]).max()
        assert err <= 0.25 * rng, f"slave {a}: max |x - x_sd| {err:.3g} m over x_sd's range {rng:.3g} m"
        assert np.ptp(s[f"x_{a}"][k]) >= 0.5 * rng


def check_run_folder(out: Path, scheme: str, kind: str) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    assert m["runner"]["kind"] == kind and m["runner"]["complete"] is True, m["runner"]
    assert (out / "figures" / "teleoperation.png").stat().st_size > 0
    # the run's config names the scheme: its name, or the file it was loaded from
    cfg = load_config(out / "config.yaml")
    assert registry.name_of(cfg.scheme) == name_of(scheme)
    for n in NODES:
        assert set(read_timeseries(out / f"{n}.csv")) >= set(Columns.of(n, cfg.scheme).names)
    return m


# ------------------------------------------------------------------ 1. lock-step run
@pytest.mark.timeout(240)
@pytest.mark.parametrize("scheme", [*SCHEMES, "example"])
def test_run(tmp_path, test_scheme, scheme):
    config, overrides = config_of(scheme, test_scheme)
    out = tmp_path / "run"
    r = invoke("run", config, *sets(overrides + ["output.figures=true"]), "--out", out)
    assert r.exit_code == 0, (r.output, r.exception)
    m = check_run_folder(out, scheme, "lockstep")
    assert m["within_limits"] is True and m["diverged"] is None
    check_follows(out, m["warmup_s"])


# ------------------------------------------------------------------ 2. three processes
@pytest.mark.multiprocess
@pytest.mark.timeout(150)
@pytest.mark.parametrize("scheme", [*SCHEMES, "example"])
def test_launch(tmp_path, test_scheme, scheme):
    """`dualtele launch` and its report with figures: one launch at a time (three processes
    on two cores; ~13 s each with warm kernels), each bounded by run_cli's timeout, which
    kills the launch's whole process group. The report's own checks are the point here, not
    the real-time run's quality: no tracking assertion (a host stall may send nodes safe)."""
    config, overrides = config_of(scheme, test_scheme)
    out = tmp_path / "run"
    r = run_cli(["launch", config, "--out", out,
                 *sets(overrides + ["output.figures=true"] + transport_overrides(f"mx-{name_of(scheme)}"))],
                timeout=120)
    assert r.returncode == 0, r.stdout
    for n in ("master1", "master2", "slave"):
        assert f"{n:>7}: ok" in r.stdout, r.stdout
    check_run_folder(out, scheme, "realtime")


# ------------------------------------------------------------------ 3. compare
@pytest.fixture
def line_colours(monkeypatch):
    """file name -> {legend label: set of line colours} of every figure saved."""
    seen: dict[str, dict[str, set]] = {}
    save = matplotlib.figure.Figure.savefig

    def spy(self, fname, *a, **kw):
        got = seen.setdefault(Path(fname).name, {})
        for ax in self.axes:
            for line in ax.get_lines():
                if not line.get_label().startswith("_"):
                    got.setdefault(line.get_label(), set()).add(line.get_color())
        return save(self, fname, *a, **kw)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    return seen


@pytest.mark.timeout(240)
def test_compare_every_scheme_in_one_call(tmp_path, test_scheme, line_colours, monkeypatch):
    """examples/pp/pp.yaml compared under every shipped scheme, the example's own (by path)
    and the test scheme's (a path relative to the current folder). The free response is left
    out here for time; the sweep below judges every scheme's."""
    monkeypatch.chdir(test_scheme)
    listed = ",".join([*registry.builtin_names(), str(EXAMPLE_SCHEME), f"{FILE_NAME}.py"])
    names = [*registry.builtin_names(), "pp", FILE_NAME]
    out = tmp_path / "cmp"
    r = invoke("compare", EXAMPLE, "--schemes", listed, "--no-free-response", "--no-progress", "--out", out)
    assert r.exit_code == 0, (r.output, r.exception)
    c = json.loads((out / "compare.json").read_text())
    assert c["schemes"] == names
    for n in names:
        res = c["results"][n]
        assert "error" not in res, f"{n}: {res['error']}"
        assert res["scheme"] == n and res["within_limits"] is True and res["nrmse"]["x_s"] < 0.5
        assert (out / n / "metrics.json").is_file()
    assert c["figures"]
    for f in c["figures"]:
        lines = line_colours[Path(f).name]
        assert set(lines) == set(names), (f, sorted(lines))
        assert all(len(cols) == 1 for cols in lines.values()), (f, lines)
        colours = [next(iter(lines[n])) for n in names]
        assert len(set(colours)) == len(names), f"{f}: schemes share a colour: {dict(zip(names, colours))}"


# ------------------------------------------------------------------ 4. sweep
@pytest.mark.timeout(240)
def test_batched_sweep_over_every_scheme(tmp_path, test_scheme):
    """`--vary scheme=...` over every scheme in the default (batch) backend: a row for every
    point with its scenario metrics and its free-response verdict. Every scheme stays within
    limits on this soft attached task (the runs above), and none is unstable: paper, direct,
    wave and pp are judged stable, tdpa's response settles off home (undecided: its
    passivity controllers leave a drift, docs/stability.md)."""
    listed = [*registry.builtin_names(), str(test_scheme / f"{FILE_NAME}.py")]
    out = tmp_path / "sweep"
    r = invoke("sweep", SMOKE, "--vary", "scheme=" + ",".join(listed), "--out", out, "--no-progress", "--json")
    assert r.exit_code == 0, (r.output, r.exception)
    s = json.loads((out / "sweep.json").read_text())
    assert s["backend"] == "batch" and s["failed"] == 0, s.get("failures")
    with open(out / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(registry.name_of(row["scheme"]) for row in rows) == sorted(map(name_of, SCHEMES))
    for row in rows:
        assert row["within_limits"] == "True" and row["backend"] == "batch", row
        assert row["verdict"] in ("stable", "undecided"), row
        assert float(row["fr_duration"]) > 0


# ------------------------------------------------------------------ 5. replay
TOL_REPLAY = 0.02           # tests/test_replay.py's reproduction tolerance


@pytest.mark.timeout(240)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_replayed_hand_under_every_scheme(test_scheme, scheme):
    """Master 1 replays the committed recording (tests/data/replay, recorded from the
    scripted operator of its operator.yaml under the paper's scheme) under each scheme. The
    recorded path and force are the person's intent and the hand's impedance reacts to the
    other loop (docs/operators.md), so the replayed master moves as that scripted operator
    does under the same scheme. Measured (max |x - x_scripted| over the recording's range):
    paper 0.41 %, direct 0.48 %, wave 0.37 %, tdpa 0.79 %, pp 0.37 %; the tolerance is
    test_replay's 2 %. Against the recording itself the other loops move the master by
    6-35 % (pp's coupling pulls it towards the slave), yet along the recorded path:
    correlation with the recorded x 0.95-1.00; a replay that lost the recording (held, zero)
    has none."""
    ref = str(test_scheme / f"{FILE_NAME}.py") if scheme == FILE else scheme
    block = yaml.safe_dump({"run": str(DATA), "what": "both"}, default_flow_style=True)
    base = DATA / "operator.yaml"
    res = run_lockstep(load_config(base, ["m1.device.driver=replay", f"m1.device.replay={block}", f"scheme={ref}"]))
    scripted = run_lockstep(load_config(base, [f"scheme={ref}"]))
    assert res.metrics["runner"]["complete"] and res.metrics["diverged"] is None
    assert res.metrics["within_limits"] is True
    rec = read_timeseries(DATA / "m1.csv")
    assert len(res.data["m1"]["t"]) == len(rec["t"])
    dev = deviation(res.data["m1"], scripted.data["m1"])
    assert dev < TOL_REPLAY, f"{scheme}: the replay leaves the scripted operator's path by {dev:.2%} of its range"
    if scheme == "paper":                    # the recording's own loop: it reproduces the recording
        assert deviation(res.data["m1"], rec) < TOL_REPLAY
    assert np.corrcoef(res.data["m1"]["x_x"], rec["x_x"])[0, 1] > 0.9


# ------------------------------------------------------------------ 6. Rerun blueprint
def blueprint_views(cfg) -> dict[str, list[str]]:
    """view name -> its entity queries, read from the blueprint as Rerun builds it."""
    from dualtele.viz.blueprint import blueprint
    bp = blueprint(cfg, lockstep=True)
    out = {}

    def walk(node):
        if hasattr(node, "contents") and hasattr(node, "origin"):     # a view
            out[node.name] = [str(q) for q in node.contents]
        for sub in getattr(node, "contents", None) or ():
            if not isinstance(sub, str):
                walk(sub)
    walk(bp.root_container)
    return out


def matches(query: str, path: str) -> bool:
    q = query.lstrip("/").removeprefix("+ ").strip()
    return path == q or (q.endswith("/**") and path.startswith(q[:-2]))


def blueprint_and_series(test_scheme, scheme):
    """The blueprint's views of a run of `scheme`, the series its nodes log, its panel."""
    from dualtele.viz.series import node_series
    config, overrides = config_of(scheme, test_scheme)
    cfg = load_config(config, overrides)
    logged = {s.path for n in NODES for s in node_series(n, Columns.of(n, cfg.scheme))
              if not s.path.endswith("/timing/period")}
    return blueprint_views(cfg), logged, registry.get(cfg.scheme).panel


def cfg_scheme(test_scheme, scheme: str) -> str:
    config, overrides = config_of(scheme, test_scheme)
    return load_config(config, overrides).scheme


@pytest.mark.parametrize("scheme", SCHEMES)
def test_blueprint_builds_and_names_the_schemes_series(test_scheme, scheme):
    """The viewer's layout for a run of each scheme, built without a viewer: the views of
    views(lockstep=True), every series the scheme's nodes log (viz/series.py with the
    scheme's columns) shown in one, and each view naming only series the scheme logs (the
    scheme's own row too: its declared panel, not the paper's S)."""
    from dualtele.viz.blueprint import views
    table, logged, _ = blueprint_and_series(test_scheme, scheme)
    assert set(table) == {v.name for v in views(lockstep=True, scheme=cfg_scheme(test_scheme, scheme))}
    queries = [q for qs in table.values() for q in qs]
    assert all(any(matches(q, p) for q in queries) for p in logged), "a logged series is in no view"
    for name, qs in table.items():
        assert all(any(matches(q, p) for p in logged) for q in qs), f"{name}: names a series {scheme} does not log"


@pytest.mark.parametrize("scheme", SCHEMES)
def test_blueprint_shows_the_schemes_panel(test_scheme, scheme):
    """The row the scheme declares for its report (registry `Panel`: the paper's S, a
    baseline's e) is a view of series the scheme logs, as the report's figure has it."""
    table, logged, panel = blueprint_and_series(test_scheme, scheme)
    rows = {name: qs for name, qs in table.items() if name.startswith(panel.name)}
    assert len(rows) == 2, sorted(table)
    assert all(any(matches(q, p) for p in logged) for qs in rows.values() for q in qs)


# ------------------------------------------------------------------ 7. linear analyses
@pytest.mark.timeout(240)
@pytest.mark.parametrize("command", [["stability"], ["stability", "--sampled"], ["passivity"]],
                         ids=["stability", "sampled", "passivity"])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_linear_analyses_model_or_refuse(test_scheme, scheme, command):
    """A scheme that declares a linear model is analysed (exit 0); one that does not is
    refused with exit status 2 and one message line naming it (analysis/models.py)."""
    config, overrides = config_of(scheme, test_scheme)
    cfg = load_config(config, overrides)
    r = invoke(command[0], config, *command[1:], *sets(overrides))
    if registry.get(cfg.scheme).model is not None:
        assert r.exit_code == 0, (r.output, r.exception)
        assert r.output.strip()
    else:
        assert r.exit_code == 2, (r.output, r.exception)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1, r.output
        assert f"the {name_of(scheme)} scheme declares no linear model" in lines[0], lines[0]
