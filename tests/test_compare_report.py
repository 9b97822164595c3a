"""`dualtele compare`'s figures and table (io/compare_figures.py): a colour for every scheme,
and a free-response column that says in words what a number cannot; the free response of a
replayed hand (analysis/freeresponse.py)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import matplotlib.colors
import matplotlib.figure
import numpy as np
import pytest

from dualtele.analysis.freeresponse import free_response, judge
from dualtele.config import load_config
from dualtele.schemes import registry
from dualtele.io.compare_figures import (free_response_cell, objective_figures, scheme_colours,
                                         table_markdown)
from dualtele.io.metrics import OBJECTIVES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_replay import DATA, replaying  # noqa: E402


def test_every_scheme_gets_its_own_colour():
    got = scheme_colours(["zeta", "paper", "alpha", "wave", "omega"])
    assert {s: got[s] for s in ("paper", "wave")} == {s: registry.get(s).colour for s in ("paper", "wave")}
    assert len(set(got.values())) == 5, got                             # distinct
    assert not set(got[s] for s in ("alpha", "omega", "zeta")) & {registry.get(s).colour for s in registry.builtin_names()}
    assert scheme_colours(["omega", "alpha", "zeta"]) == {s: got[s] for s in ("omega", "alpha", "zeta")}   # any order
    assert all(matplotlib.colors.to_hex(c) != "#000000" for c in got.values())
    many = scheme_colours([f"s{i}" for i in range(12)])
    assert len(set(many.values())) == 12


def _entry(scheme: str) -> dict:
    t = np.linspace(0, 1, 11)
    return {"scheme": scheme, "series": {o: {"t": t, **{f"{w}_{a}": t for w in ("actual", "desired") for a in "xy"}}
                                         for o in OBJECTIVES}}


def test_the_objective_figures_draw_an_unknown_scheme_in_colour(tmp_path, monkeypatch):
    colours: dict[str, set] = {}
    save = matplotlib.figure.Figure.savefig

    def spy(self, fname, *a, **kw):
        for line in self.axes[0].get_lines():
            colours.setdefault(line.get_label(), set()).add(matplotlib.colors.to_hex(line.get_color()))
        return save(self, fname, *a, **kw)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    objective_figures([_entry("paper"), _entry("newscheme")], tmp_path, "t")
    assert colours["paper"] == {matplotlib.colors.to_hex(registry.get("paper").colour)}
    assert colours["newscheme"] == {matplotlib.colors.to_hex(scheme_colours(["newscheme"])["newscheme"])}
    assert "#000000" not in colours["newscheme"]


def test_a_response_that_settles_off_home_is_undecided_and_says_so():
    """A state that settles at a constant size after the pulse (a held input, a position
    drift) has a growth rate of zero: undecided, and the reason says it settled."""
    t = np.arange(0.0, 30.0, 0.01)
    x = 1e-3 * (1 + np.exp(-t) * np.cos(5 * t))            # decays onto 1 mm off home
    zeros = np.zeros_like(t)
    data = {"slave": {"t": t, "x_x": x, "x_y": zeros, "saturated": zeros}}
    v = judge(SimpleNamespace(data=data, metrics={}), 0.2, 0.3)
    assert v["verdict"] == "undecided" and abs(v["growth_rate"]) < 1e-3, v
    assert v["reason"].startswith("settled off home"), v["reason"]
    cell = free_response_cell(v)
    assert cell.startswith("undecided: settled off home") and "0.000" not in cell
    assert free_response_cell(v, short=True) == "undecided: settled off home"


def test_the_table_gives_a_rate_only_where_it_means_something():
    fr = {"verdict": "stable", "growth_rate": -0.5, "growth_lo": -0.6, "growth_hi": -0.4, "reason": "x"}
    assert free_response_cell(fr) == "stable (-0.500)"
    decayed = dict(fr, growth_rate=None, reason="decayed to 1e-09 of its peak by t = 9.25 s")
    assert free_response_cell(decayed) == "stable: decayed to 1e-09 of its peak by t = 9.25 s"
    wide = dict(fr, verdict="undecided", growth_rate=-1e-5, reason="the rate's confidence interval contains zero")
    assert free_response_cell(wide) == "undecided: the rate's confidence interval contains zero"


@pytest.mark.timeout(300)
def test_a_replayed_hand_has_the_free_response_of_its_scripted_hand():
    """The free response replaces the operators' intents by the pulse; a replayed hand is an
    intent too. Left in place it played its recording and then held its last force and
    position, so the response settled off home: undecided at a rate of +0.000 whatever the
    scheme. Replaced by the scripted operator with the same hand, the verdict is the scripted
    config's, and it says that the hand was replaced."""
    replayed = free_response(replaying(DATA / "operator.yaml", DATA, masters=("m1",)))
    scripted = free_response(load_config(DATA / "operator.yaml"))
    assert replayed["verdict"] == scripted["verdict"] != "undecided", (replayed, scripted)
    assert replayed["growth_rate"] == pytest.approx(scripted["growth_rate"], rel=1e-9, abs=1e-12)
    assert replayed["note"].startswith("m1: replayed hand replaced") and "note" not in scripted


@pytest.mark.timeout(300)
def test_compare_of_a_replayed_hand_tabulates_a_verdict(tmp_path):
    from dualtele.analysis.compare import compare
    cfg = replaying(DATA / "operator.yaml", DATA, masters=("m1",))
    s = compare(cfg, "operator.yaml", ("paper",), tmp_path / "cmp", workers=1, progress=False)
    row = next(ln for ln in s["table_markdown"].splitlines() if ln.startswith("| paper |"))
    cell = row.split("|")[3].strip()
    assert cell.startswith(("stable (", "unstable (")), row
    assert "Free response: m1: replayed hand replaced" in (tmp_path / "cmp" / "compare.md").read_text()
    assert table_markdown([]).count("\n") == 1                           # no entries: the head only
