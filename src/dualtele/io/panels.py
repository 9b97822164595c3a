"""What the run figures (io/figures.py) plot under each control scheme, and so which columns
a report must read back for them (runtime/report.py reads a three-process run's CSVs only in
part). Kept free of matplotlib so that the report can ask before it draws anything.

The third row of `teleoperation.png` plots one signal of the slave's per scheme: the paper's
sliding variable S (eq. 19), or a baseline's tracking error e = x_s - x_sd (docs/schemes.md).
`third_panel` is the one place that decides it."""

from __future__ import annotations

from dataclasses import dataclass

from dualtele.topology import AXES, signal


@dataclass(frozen=True)
class Panel:
    """One of the slave's signals, as a figure row plots it."""
    signal: str                 # the slave's signal (topology.py), plotted per axis
    label: str                  # legend, TeX
    name: str                   # the y label's words, before the axis and the unit

    def ylabel(self, axis: str, scheme: str = "paper") -> str:
        return f"{self.name} {axis} [{signal('slave', self.signal, scheme).unit}]"


_SLIDING = Panel("S", "$S$", "sliding variable S")
_TRACKING = Panel("e", "$e = x_s - x_{sd}$", "tracking error e")


def third_panel(scheme: str) -> Panel:
    """The signal the third row of the run figure plots under `scheme`: S for the paper's
    scheme, the tracking error e for a baseline (which has no S)."""
    return _SLIDING if scheme == "paper" else _TRACKING


# per node, the signals the first two rows plot (the same under every scheme)
_ROWS = {"m1": ("x", "F_h", "F_h_hat"), "m2": ("x", "F_h", "F_h_hat"), "slave": ("x", "x_sd", "F_e")}


def figure_columns(scheme: str) -> dict[str, set[str]]:
    """Per node, the recorded columns `write_figures` reads under `scheme`."""
    sigs = {n: set(s) for n, s in _ROWS.items()}
    sigs["slave"].add(third_panel(scheme).signal)
    return {n: {"t"} | {f"{s}_{a}" for s in ss for a in AXES} for n, ss in sigs.items()}
