"""`dualtele compare`'s figures and table (io/compare_figures.py): a colour for every scheme,
and a free-response column that says in words what a number cannot; the free response of a
replayed hand (analysis/freeresponse.py)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.colors
import matplotlib.figure
import numpy as np

from dualtele.io.compare_figures import SCHEME_COLOURS, objective_figures, scheme_colours
from dualtele.io.metrics import OBJECTIVES


def test_every_scheme_gets_its_own_colour():
    got = scheme_colours(["zeta", "paper", "alpha", "wave", "omega"])
    assert {s: got[s] for s in ("paper", "wave")} == {s: SCHEME_COLOURS[s] for s in ("paper", "wave")}
    assert len(set(got.values())) == 5, got                             # distinct
    assert not set(got[s] for s in ("alpha", "omega", "zeta")) & set(SCHEME_COLOURS.values())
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
    assert colours["paper"] == {matplotlib.colors.to_hex(SCHEME_COLOURS["paper"])}
    assert colours["newscheme"] == {matplotlib.colors.to_hex(scheme_colours(["newscheme"])["newscheme"])}
    assert "#000000" not in colours["newscheme"]
