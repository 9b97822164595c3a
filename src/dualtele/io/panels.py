"""What the run figures (io/figures.py) plot under each control scheme, and so which columns
a report must read back for them (runtime/report.py reads a three-process run's CSVs only in
part). Kept free of matplotlib so that the report can ask before it draws anything.

The third row of `teleoperation.png` plots the one signal of the slave's that the scheme's
declaration names (`panel`): the paper's sliding variable S (eq. 19), a baseline's tracking
error e = x_s - x_sd (docs/schemes.md)."""

from __future__ import annotations

from dualtele.schemes import registry
from dualtele.schemes.registry import Panel
from dualtele.topology import AXES, signal


def third_panel(scheme: str) -> Panel:
    """The row the scheme declares (schemes/registry.py `Panel`): the paper's S, a baseline's e."""
    return registry.get(scheme).panel


def ylabel(panel: Panel, axis: str, scheme: str) -> str:
    """The row's y label: its words, the axis and the signal's declared unit."""
    return f"{panel.name} {axis} [{signal('slave', panel.signal, scheme).unit}]"


# per node, the signals the first two rows plot (the same under every scheme)
_ROWS = {"m1": ("x", "F_h", "F_h_hat"), "m2": ("x", "F_h", "F_h_hat"), "slave": ("x", "x_sd", "F_e")}


def figure_columns(scheme: str) -> dict[str, set[str]]:
    """Per node, the recorded columns `write_figures` reads under `scheme`."""
    sigs = {n: set(s) for n, s in _ROWS.items()}
    sigs["slave"].add(third_panel(scheme).signal)
    return {n: {"t"} | {f"{s}_{a}" for s in ss for a in AXES} for n, ss in sigs.items()}
