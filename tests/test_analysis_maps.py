"""Sweep maps: a colour scale whatever the verdicts, in the CSV's growth rate (< 0 decays); the
boundary drawn only where the grid supports it, cells otherwise; units on the axes; titles that fit."""

import matplotlib
import pytest

from dualtele.analysis.grid import parse_vary
from dualtele.analysis.maps import figure, plot_map

matplotlib.use("Agg")


def rows_2d(margin, analytic=True, kes=(50, 150, 300, 500), d1s=(0.1, 0.3, 0.5, 0.7)):
    out = []
    for d1 in d1s:
        for ke in kes:
            m = margin(d1, ke)
            r = {"d1": d1, "env.K_e": ke, "verdict": "stable" if m > 0.01 else ("unstable" if m < -0.01 else "undecided"),
                 "growth_rate": -m, "growth_lo": -m - 0.01, "growth_hi": -m + 0.01, "nrmse_x_s": 0.1}
            if analytic:
                r.update(sa_growth_rate=-m, an_growth_rate=-(m - 0.2))
            out.append(r)
    return out


def inside(fig, artist):
    fig.canvas.draw()
    box, fb = artist.get_window_extent(), fig.bbox
    return box.x0 >= fb.x0 - 1 and box.x1 <= fb.x1 + 1 and box.y1 <= fb.y1 + 1


def test_all_unstable_map_still_has_a_colour_scale_and_a_title_that_fits(tmp_path):
    axes = [parse_vary("d1=0.1:0.7:0.2"), parse_vary("env.K_e=50,150,300,500")]
    fig = figure(rows_2d(lambda d1, ke: -0.1 - ke / 1000, analytic=False), axes,
                 title="a-config-file-with-a-rather-long-name-that-would-be-cut.yaml")
    bars = [a for a in fig.axes if a.get_ylabel().startswith("growth_rate [1/s]")]
    assert len(bars) == 1 and "< 0 decays" in bars[0].get_ylabel()      # the CSV's column, the CSV's sign
    assert inside(fig, fig._suptitle)
    plot_map(rows_2d(lambda d1, ke: -0.1), axes, tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 10_000


def test_boundary_lines_where_the_margin_changes_sign():
    axes = [parse_vary("d1=0.1:0.7:0.2"), parse_vary("env.K_e=5,50,150,500")]
    fig = figure(rows_2d(lambda d1, ke: 0.3 - ke / 1000 - d1 / 10, kes=(5, 50, 150, 500)), axes, title="exp1.yaml")
    ax = fig.axes[0]
    zero_lines = [c for c in ax.collections if getattr(c, "levels", None) is not None and list(c.levels) == [0.0]]
    assert len(zero_lines) == 2                             # sampled (solid) and continuous (dashed)
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "d1 [s]" and ax.get_ylabel() == "env.K_e [N/m]"
    assert any(a.get_ylabel().startswith("sa_growth_rate [1/s]") for a in fig.axes)


def test_a_small_grid_is_cells_with_values_and_no_boundary():
    """A 2x2 grid: four points cannot place a boundary; each is a cell (blue: decays, red: grows)
    with its growth rate written in it, and the legend says no boundary is drawn."""
    axes = [parse_vary("d1=0.1,0.4"), parse_vary("env.K_e=50,500")]
    rows = rows_2d(lambda d1, ke: 0.3 - ke / 1000 - d1 / 10, analytic=False, kes=(50, 500), d1s=(0.1, 0.4))
    fig = figure(rows, axes, title="exp3_hard.yaml")
    ax = fig.axes[0]
    assert not [c for c in ax.collections if getattr(c, "levels", None) is not None]     # no contour at all
    mesh = [c for c in ax.collections if type(c).__name__ == "QuadMesh"]
    assert len(mesh) == 1
    m = mesh[0]
    colours = m.cmap(m.norm(m.get_array().ravel()))         # row-major over (K_e, d1)
    rate = {(r["d1"], r["env.K_e"]): r["growth_rate"] for r in rows}
    for (j, ke), (i, d1) in ((a, b) for a in enumerate((50, 500)) for b in enumerate((0.1, 0.4))):
        red, blue = colours[j * 2 + i][0], colours[j * 2 + i][2]
        assert (blue > red) == (rate[(d1, ke)] < 0), (d1, ke, colours[j * 2 + i])
    texts = {t.get_text() for t in ax.texts}
    assert {f"{v:+.3g}" for v in rate.values()} <= texts
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("no boundary" in t for t in legend) and not any(t.startswith("boundary") for t in legend)
    assert ax.get_xlabel() == "d1 [s]" and ax.get_ylabel() == "env.K_e [N/m]"


@pytest.mark.parametrize("n_axes", [1, 3])
def test_one_axis_and_three_axis_sweeps(n_axes):
    axes = [parse_vary("d1=0.1:0.7:0.2")]
    rows = [{"d1": d1, "verdict": "stable", "growth_rate": -0.2, "growth_lo": -0.25, "growth_hi": -0.15,
             "sa_growth_rate": -0.21, "an_growth_rate": -0.1, "nrmse_x_s": 0.05, "env.K_e": ke, "alpha": al}
            for d1 in (0.1, 0.3, 0.5, 0.7) for ke in (50, 150) for al in (0.3, 0.7)]
    if n_axes == 3:
        axes += [parse_vary("env.K_e=50,150"), parse_vary("alpha=0.3,0.7")]
    fig = figure(rows if n_axes == 3 else [r for r in rows if r["env.K_e"] == 50 and r["alpha"] == 0.3], axes, "t.yaml")
    titled = [a.get_title() for a in fig.axes if a.get_title()]
    if n_axes == 1:
        assert fig.axes[0].get_ylabel() == "growth rate [1/s] (< 0 decays)"
        assert fig.axes[1].get_ylabel().startswith("NRMSE") and fig.axes[1].get_xlabel() == "d1 [s]"
        # every series on the one axis in the CSV's sign: the stable points' rates below zero
        ys = [y for line in fig.axes[0].get_lines() for y in line.get_ydata() if y != 0]
        assert ys and max(ys) < 0
    else:
        assert titled == ["alpha = 0.3", "alpha = 0.7"]
    assert inside(fig, fig._suptitle)
