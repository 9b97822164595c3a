"""The paper's symbols, declared once with the signals (topology.py), name the metrics'
objectives, the figures' series and the Rerun series alike."""

import pytest

from dualtele.io.figures import COLOURS
from dualtele.io.metrics import OBJECTIVES
from dualtele.io.timeseries import Columns
from dualtele.schemes.registry import builtin_names
from dualtele.topology import symbol, tex
from dualtele.viz.series import node_series


def test_symbols_of_the_paper():
    assert [symbol("slave", "x"), symbol("m1", "x"), symbol("m2", "x")] == ["x_s", "x_m1", "x_m2"]
    assert [symbol("m1", "r"), symbol("m2", "x_des"), symbol("m2", "F_h_hat")] == ["F_hd1", "x_m2d", "F_h2_hat"]
    assert [tex("x_m1"), tex("F_h2_hat"), tex("S")] == ["x_{m1}", r"\hat F_{h2}", "S"]
    with pytest.raises(KeyError, match="no paper symbol"):
        symbol("m1", "F_cmd")


def test_objectives_named_by_the_actual_signals_symbol():
    # metrics.json's keys (tests and sweeps read them): unchanged, in this order
    assert list(OBJECTIVES) == ["x_s", "x_m1", "x_m2", "F_h1", "F_h2", "F_e"]
    assert OBJECTIVES["x_m2"] == ("m2", "x", "x_des") and OBJECTIVES["F_h1"] == ("m1", "F_h", "r")


@pytest.mark.parametrize("scheme", builtin_names())
def test_every_plotted_series_has_a_colour(scheme):
    for node in ("m1", "m2", "slave"):
        keys = {s.colour for s in node_series(node, Columns.of(node, scheme)) if s.column >= 0}
        assert keys and keys <= set(COLOURS), (node, keys - set(COLOURS))
