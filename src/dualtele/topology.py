"""The one declaration of the system: its nodes, its channels and every node's signals.

Everything that lays out per-tick data is derived from here: the wire format's payload
(`messages/codec.py`), the magnitude check of received messages (`messages/validate.py`),
the recorded columns (`io/timeseries.py`), the compiled kernels' index tables (`nodes/`),
the Rerun entity paths (`viz/`) and the column tables of docs/outputs.md
(`dualtele schema --outputs`).

A node's *signal vector* is one flat float64 array: `t`, then the signals it sends (one
contiguous block: the message payload is a byte copy of that slice), then its own signals,
then, per peer, a received block `rx_<peer>_seq` plus a copy of that peer's sent signals
(`rx_<peer>_<signal>`), which the inbox overwrites with each newer message it accepts. The
recorded row is that vector. Adding a field to a message is one `Signal(..., sent=True)` line
below plus the kernel line that computes it.

Each control scheme (`scheme:` in the config, docs/schemes.md) declares its signals in its
own module (dualtele/schemes/, docs/extending.md), built from the shared signals below: the
paper's is the layout and wire format the project has always had; the baselines keep the
paper's measured and objective signals under the same names and add what their channels carry
(wave variables, energies), so that one layout never serves two schemes. Every function here
takes the scheme's reference (schemes/registry.py), "paper" by default.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from dualtele.schemes import registry

AXES = ("x", "y")
JOINTS = ("1", "2")
NODES = ("m1", "m2", "slave")
ROLE = {"m1": "master", "m2": "master", "slave": "slave"}
LIMIT_KINDS = ("position", "velocity", "acceleration", "force")


@dataclass(frozen=True)
class Channel:
    """A bidirectional link with one configured delay (`delays.<name>`), the same both ways."""
    name: str
    a: str
    b: str


CHANNELS = (Channel("d1", "m1", "slave"), Channel("d2", "m2", "slave"), Channel("d3", "m1", "m2"))


def channel(a: str, b: str) -> Channel:
    for c in CHANNELS:
        if {c.a, c.b} == {a, b}:
            return c
    raise ValueError(f"no channel between {a} and {b}")


def peers(node: str) -> tuple[str, ...]:
    """The nodes `node` exchanges messages with, the slave first (a master's order: slave,
    other master; the slave's: m1, m2)."""
    return tuple(sorted((c.b if c.a == node else c.a for c in CHANNELS if node in (c.a, c.b)),
                        key=lambda p: (p != "slave", p)))


@dataclass(frozen=True)
class Signal:
    name: str
    width: int                  # 1, or 2 (task axes x, y unless `labels`)
    unit: str
    doc: str
    sent: bool = False          # part of the node's message payload
    limit: str | None = None    # sent signals: which `safety.max_*` bounds a received value
    labels: tuple[str, ...] = AXES
    symbol: str = ""            # the paper's symbol: {n} the node's tag (m1, m2, s), {i} the master's number

    def columns(self, prefix: str = "") -> list[str]:
        name = prefix + self.name
        return [name] if self.width == 1 else [f"{name}_{s}" for s in self.labels[:self.width]]


# the signals both roles have
T = Signal("t", 1, "s", "experiment time")
X_MEAS = Signal("x_meas", 2, "m", "measured tip position from home (with sensor noise)", True, "position")
XD_MEAS = Signal("xd_meas", 2, "m/s", "measured tip velocity", True, "velocity")
X = Signal("x", 2, "m", "true tip position (simulation; else measured)", symbol="x_{n}")
XD = Signal("xd", 2, "m/s", "true tip velocity (simulation; else measured)")
SAFE = Signal("safe", 1, "-", "1 in safe mode (docs/faults.md)")
ENGAGE = Signal("engage", 1, "-", "the law's weight g in [0, 1] (ramps in and out)")

F_H_USED = Signal("F_h_used", 2, "N", "the hand force the controller used (`force_source`)", True, "force")
F_H = Signal("F_h", 2, "N", "true hand force on the stylus (simulation; else the sensor's)", symbol="F_h{i}")
F_H_SENSOR = Signal("F_h_sensor", 2, "N", "hand-force sensor reading (with noise)")
X_DES = Signal("x_des", 2, "m", "the master's desired position x_mid as it saw it (eqs. 5, 6)", symbol="x_m{i}d")
SAT_M = Signal("saturated", 1, "-", "1 where the command was limited by `force_limit`")
F_E_USED = Signal("F_e_used", 2, "N", "the environment force the controller used (`force_source`)", True, "force")
F_E = Signal("F_e", 2, "N", "true environment force (simulation; else the sensor's)", symbol="F_e")
F_E_SENSOR = Signal("F_e_sensor", 2, "N", "force sensor reading (with noise)")
X_SD = Signal("x_sd", 2, "m", "desired slave position (eq. 4) as the slave saw it", symbol="x_sd")
E = Signal("e", 2, "m", "tracking error (eq. 17)")
ED = Signal("ed", 2, "m/s", "tracking error rate (eq. 16)")
F_ED = Signal("F_ed", 2, "N", "desired environment force (eq. 9) as the slave saw it", symbol="F_ed")
TAU = Signal("tau", 2, "N m", "joint torques commanded", labels=JOINTS)
SAT_S = Signal("saturated", 1, "-", "1 where the command was limited by `torque_limit`")

@dataclass(frozen=True)
class Received:
    """Where a node keeps the newest message accepted from one peer."""
    peer: str
    seq: int                    # column of the message's sequence number (0: none yet)
    payload: slice              # columns holding the peer's sent signals, in its order
    signals: dict               # peer signal name -> slice (or int) of this node's vector


@dataclass(frozen=True)
class Layout:
    node: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    docs: tuple[str, ...]
    index: dict                 # signal name (own, or rx_<peer>_<name>) -> slice, or int for width 1
    sent: slice                 # the payload block
    limits: tuple[str, ...]     # per payload value: its limit kind
    rx: dict                    # peer -> Received

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str):
        return self.index[name]

    def start(self, name: str) -> int:
        i = self.index[name]
        return i.start if isinstance(i, slice) else i

    def schema(self) -> dict[str, str]:
        return dict(zip(self.names, self.units))


def own_signals(node: str, scheme: str = "paper") -> tuple[Signal, ...]:
    """The signals `node` declares under `scheme` (its declaration: dualtele/schemes/)."""
    return registry.get(scheme).signals[ROLE[node]]


def sent_signals(node: str, scheme: str = "paper") -> tuple[Signal, ...]:
    return tuple(s for s in own_signals(node, scheme) if s.sent)


@cache
def layout(node: str, scheme: str = "paper") -> Layout:
    """The signal vector of `node` under `scheme` (cached: the same object for every caller)."""
    if node not in ROLE:
        raise ValueError(f"unknown node {node!r} (one of {', '.join(NODES)})")
    names: list[str] = []
    units: list[str] = []
    docs: list[str] = []
    index: dict = {}

    def add(sig: Signal, prefix: str = "", doc: str | None = None) -> slice | int:
        start = len(names)
        cols = sig.columns(prefix)
        names.extend(cols)
        units.extend([sig.unit] * len(cols))
        docs.extend([doc or sig.doc] * len(cols))
        where = start if sig.width == 1 else slice(start, start + sig.width)
        index[prefix + sig.name] = where
        return where

    own = own_signals(node, scheme)
    sigs = [own[0]] + [s for s in own if s.sent] + [s for s in own[1:] if not s.sent]
    sent_start = None
    for s in sigs:
        where = add(s)
        if s.sent and sent_start is None:
            sent_start = where.start if isinstance(where, slice) else where
    sent = slice(sent_start, sent_start + sum(s.width for s in own if s.sent))
    limits = tuple(s.limit for s in own if s.sent for _ in range(s.width))
    rx = {}
    for p in peers(node):
        pre = f"rx_{p}_"
        seq = add(Signal("seq", 1, "-", ""), pre, f"sequence number of the newest message accepted from {p} (0: none yet)")
        first = len(names)
        got = {s.name: add(s, pre, f"received from {p}: {s.doc}") for s in sent_signals(p, scheme)}
        rx[p] = Received(p, seq, slice(first, len(names)), got)
    return Layout(node, tuple(names), tuple(units), tuple(docs), index, sent, limits, rx)


NODE_TAG = {"m1": "m1", "m2": "m2", "slave": "s"}       # a node's subscript in the paper's symbols


def signal(node: str, name: str, scheme: str = "paper") -> Signal:
    """The declaration of a node's own signal `name`."""
    for s in own_signals(node, scheme):
        if s.name == name:
            return s
    raise KeyError(f"{node} has no signal {name!r} under the {scheme} scheme")


def symbol(node: str, name: str, scheme: str = "paper") -> str:
    """The paper's symbol of a node's signal, as the metrics, figures and Rerun views name it:
    the slave's `x` is `x_s`, master 1's `r` is `F_hd1`, its `x_des` is `x_m1d`."""
    s = signal(node, name, scheme)
    if not s.symbol:
        raise KeyError(f"{node}'s {name} has no paper symbol (topology.py)")
    return s.symbol.format(n=NODE_TAG[node], i=node[1:] if ROLE[node] == "master" else "")


def tex(sym: str) -> str:
    """A symbol in TeX: x_m1 -> x_{m1}, F_h1_hat -> \\hat F_{h1}."""
    hat = sym.endswith("_hat")
    base, _, sub = sym.removesuffix("_hat").partition("_")
    out = f"{base}_{{{sub}}}" if sub else base
    return rf"\hat {out}" if hat else out


def entity_path(node: str, name: str, axis: str = "") -> str:
    """The Rerun entity of one column: `<node>/<signal>[/<axis>]`, received signals under
    `<node>/rx/<peer>/<signal>[/<axis>]`."""
    for p in peers(node):
        pre = f"rx_{p}_"
        if name.startswith(pre):
            name = f"rx/{p}/{name[len(pre):]}"
            break
    return f"{node}/{name}/{axis}" if axis else f"{node}/{name}"


def payload_size(node: str, scheme: str = "paper") -> int:
    """Float64 values in a message of `node`."""
    return sum(s.width for s in sent_signals(node, scheme))


def outputs_markdown(scheme: str = "paper") -> str:
    """The column tables of docs/outputs.md (one scheme's), generated from the declaration."""
    out = []
    for role, nodes in (("master", "`m1.csv`, `m2.csv`"), ("slave", "`slave.csv`")):
        node = "m1" if role == "master" else "slave"
        out.append(f"#### {role.capitalize()} ({nodes})\n")
        out.append("| column | unit | meaning |\n|---|---|---|")
        for s in own_signals(node, scheme):
            cols = ", ".join(f"`{c}`" for c in s.columns())
            out.append(f"| {cols} | {s.unit} | {s.doc}{' (sent)' if s.sent else ''} |")
        for p in peers(node):
            shown = p if role == "slave" or p == "slave" else "m2 (m1.csv) / m1 (m2.csv)"
            pre = "rx_<other>_" if shown.startswith("m2 (") else f"rx_{p}_"
            out.append(f"| `{pre}seq` | - | sequence number of the newest message accepted from {shown} (0: none yet) |")
            for s in sent_signals(p, scheme):
                out.append(f"| `{pre}{s.name}` | {s.unit} | received from {shown}: {s.doc} |")
        out.append("")
    return "\n".join(out)
