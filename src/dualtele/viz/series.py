"""What each node logs to Rerun: its series (entity path, legend label, colour key, where in
the row), chosen from the node's columns, and the decimation to a logging rate.

Entity paths (topology.entity_path): `<node>/<signal>/<axis>` for the node's vector columns
(`m1/x/x`, `slave/S/y`), `<node>/<signal>` for scalar columns, `<node>/rx/<peer>/<signal>/<axis>`
for what it received (with `signals: all`), `<node>/delay/<peer>` for the measured delay of the
channel peer -> node and `<node>/timing/period` for the loop period (node processes only: the
lock-step runner has no loop of its own to time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dualtele.io.panels import third_panel
from dualtele.topology import NODE_TAG, NODES, ROLE, entity_path, peers, symbol
PEERS = {n: peers(n) for n in NODES}
# the column holding the sequence number of the newest message accepted from each peer
SEQ_COLUMN = {(n, p): f"rx_{p}_seq" for n in NODES for p in PEERS[n]}


@dataclass(frozen=True)
class Series:
    path: str          # entity path
    label: str         # legend name: the same in every view
    colour: str | None  # key of dualtele.io.figures.COLOURS
    column: int        # index into the node's row, or -1 - k for the k-th derived value


PLOTTED = {"master": ("x", "F_h", "F_h_hat", "r"), "slave": ("x", "x_sd", "F_e", "F_e_hat", "F_ed")}


PANEL_COLOUR = "S"           # the figures' colour of the scheme's own row (io/figures.py COLOURS)


def _plot_signals(node: str, scheme: str = "paper") -> list[tuple[str, str, str]]:
    """(column signal, label, colour key) of the signals the paper-style views show: the label
    is the signal's paper symbol (topology.py); the slave adds its scheme's declared panel
    signal, in the panel's colour."""
    out = [(name, symbol(node, name), symbol(node, name)) for name in PLOTTED[ROLE[node]]]
    if ROLE[node] == "slave":
        sig = third_panel(scheme).signal
        try:
            label = symbol(node, sig, scheme)
        except KeyError:                    # declared without a paper symbol: its name
            label = sig
        out.append((sig, label, PANEL_COLOUR))
    return out


def _axis_suffixes(columns, name: str) -> list[tuple[str, int]]:
    sl = columns.slices[name]
    if isinstance(sl, int):
        return [("", sl)]
    return [(columns.names[j][len(name) + 1:], j) for j in range(sl.start, sl.stop)]


def node_series(node: str, columns, signals: str = "plots") -> list[Series]:
    """Every series a node logs, row-sourced first, then the derived delays and period."""
    out: list[Series] = []
    seen: set[str] = set()
    for name, label, colour in _plot_signals(node, columns.scheme):
        if name not in columns.slices:
            continue
        for sfx, j in _axis_suffixes(columns, name):
            out.append(Series(f"{node}/{name}/{sfx}", label, colour, j))
        seen.add(name)
    if signals == "all":
        for name in columns.slices:
            if name == "t" or name in seen:
                continue
            for sfx, j in _axis_suffixes(columns, name):
                path = entity_path(node, name, sfx)
                out.append(Series(path, f"{name}{'_' + sfx if sfx else ''} ({node})", None, j))
    k = 0
    for peer in PEERS[node]:
        ch = f"{peer}->{node}"
        out.append(Series(f"{node}/delay/{peer}", ch, ch, -1 - k))
        k += 1
    tag = f"T_{NODE_TAG[node]}"
    out.append(Series(f"{node}/timing/period", tag, tag, -1 - k))
    return out


def derived_names(node: str) -> list[str]:
    """Keys of the derived values, in order: `delay/<peer>`..., `period`."""
    return [f"delay/{p}" for p in PEERS[node]] + ["period"]


def decimation(rate: float, row_period: float) -> int:
    """Keep every m-th recorded row so that at most `rate` samples a second are logged."""
    if rate <= 0:
        return 1
    return max(1, int(math.ceil(1.0 / (rate * row_period) - 1e-9)))
