"""Where the commands meet the user: the same key names for `--set` and `--vary`, a "did you
mean" for a mistyped key, no file written into the current folder unasked, and a terminal
table that fits a terminal."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from dualtele.analysis.grid import parse_vary
from dualtele.cli import cli
from dualtele.config import load_config
from dualtele.config.keys import SHORTCUTS, schema_keys
from mp_helpers import SMOKE


@pytest.mark.parametrize("short", list(SHORTCUTS))
def test_set_and_vary_take_the_same_shortcuts(short):
    """`--vary d1=...` and `--set d1=...` mean the same keys (`d`: all three delays)."""
    axis = parse_vary(f"{short}=0.15,0.25")
    assert axis.keys == SHORTCUTS[short]
    cfg = load_config(SMOKE, [f"{short}=0.15"])
    base = load_config(SMOKE)
    for k in ("d1", "d2", "d3"):
        want = 0.15 if f"delays.{k}" in SHORTCUTS[short] else getattr(base.delays, k)
        assert getattr(cfg.delays, k) == want, (short, k)
    assert all(full in schema_keys() for full in SHORTCUTS[short])


@pytest.mark.parametrize("typo, meant", [
    ("alpah=0.3", "alpha"),
    ("timing.tss=0.01", "timing.Ts"),
    ("safety.stale_gapp=0.1", "safety.stale_gap"),
    ("network.al.delay.jitter=0.01", "network.all"),
    ("K_e=100", "env.K_e"),
    ("m1.operator.force.x={kind: sine, amplitud: 1, freq: 1}", "m1.operator.force.x.amplitude"),
])
def test_unknown_key_gets_did_you_mean(typo, meant):
    r = CliRunner().invoke(cli, ["validate", str(SMOKE), "--set", typo])
    assert r.exit_code == 2, r.output
    assert "unknown key" in r.output and f"did you mean {meant}" in r.output, r.output


def test_unknown_key_far_from_any_gets_no_guess(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: x\nzzqqxx: 1\n")
    r = CliRunner().invoke(cli, ["validate", str(cfg)])
    assert r.exit_code == 2 and "zzqqxx: unknown key" in r.output and "did you mean" not in r.output, r.output


def test_passivity_writes_a_figure_only_where_asked(tmp_path, monkeypatch):
    """Without --plot nothing is written (it used to drop <config>-passivity.png into the
    current folder); with --plot/--figure the PNG is where it was asked for."""
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: p\ndelays: {d1: 0.4, d2: 0.2, d3: 0.5}\n")
    r = CliRunner().invoke(cli, ["passivity", str(cfg)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]
    assert "figure: none" in r.output
    fig = tmp_path / "figs" / "p.png"
    r = CliRunner().invoke(cli, ["passivity", str(cfg), "--figure", str(fig)])
    assert r.exit_code == 0, r.output
    assert fig.stat().st_size > 1000 and f"figure: {fig}" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml", "figs"]


@pytest.mark.timeout(240)
def test_compare_prints_a_narrow_table_and_names_the_full_one(tmp_path):
    """The terminal gets the key columns in lines that fit a terminal; compare.md, which the
    last line names, has the full table (every objective, forces, energies)."""
    out = tmp_path / "cmp"
    r = CliRunner().invoke(cli, ["compare", str(SMOKE), "--schemes", "paper,direct", "--out", str(out),
                                 "--no-free-response", "--no-progress", "--set", "timing.duration=1",
                                 "--set", "output.figures=false"])
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert all(len(line) <= 100 for line in lines[:-1]), lines
    assert lines[0].split() == ["scheme", "free", "response", "(1/s)", "within", "limits", "NRMSE", "x_s",
                                "NRMSE", "F_e", "peak", "F_e", "[N]"]
    assert [ln.split()[0] for ln in lines[1:3]] == ["paper", "direct"]
    assert "|" not in r.output
    assert str(out / "compare.md") in lines[-1]
    full = (out / "compare.md").read_text()
    head = next(ln for ln in full.splitlines() if ln.startswith("| scheme"))
    assert head.count("|") - 1 == 14
