"""Declared blocks: the flat float64 vectors the compiled kernels address (parameters, state,
observations, terms), and the index tables into a node's signal vector, each declared once.

A `Block` is a list of fields (name, width, unit, doc). From it come the offsets the kernels
use (`block.at`, a namedtuple of ints: numba freezes a global namedtuple of ints into the
compiled code as constants, so `p[P.Ts]` costs what `p[6]` did), the size, zeroed vectors or
tables of such rows of any dtype (`block.zeros(n, dtype=np.int64)`: an int64 block such as a
node's counters needs the offsets only), and the packing of float64 values by name
(`block.pack(Ts=..., M=...)`, which refuses an unknown or a missing name). A law's block
extends a shared one (`extend`): the shared fields keep their offsets, so that a kernel
written against the shared block reads any extension.

An `IndexTable` declares which signals of a node's vector (topology.py) a kernel reads or
writes, by field name and layout key (`"x_meas"`, `"rx_slave_F_e_used"`; `{me}` and `{other}`
stand for the node and a master's other master). `table.at` gives each entry's position in
the table and `table.build(layout, node)` the table of first columns for one layout, so that
the vector's layout lives in topology.py alone.

`codes(title, names)` numbers a declared tuple of names 0, 1, ... (a namedtuple, frozen into
kernels as `at` is): the enum-like codes a kernel returns or an array's rows are indexed by.

    P = Block("master params", (Field("Ts", 1, "s"), Field("M", 1, "kg"), Field("A", 16)))
    P.at.A                   # -> 2: the offset kernels read, p[P.at.A:P.at.A + 16]
    P.size                   # -> 18
    P.pack(Ts=1e-3, M=0.1, A=np.eye(4))   # -> the vector; a missing or unknown name: ValueError
    Q = P.extend("wave master params", (Field("b", 1, "N s/m"),))   # Q.at.Ts == P.at.Ts
    P.zeros(3, dtype=np.int64).shape   # -> (3, 18): three rows of the block
    codes("span end", ("span", "grow")).grow   # -> 1
"""

from __future__ import annotations

import keyword
from collections import namedtuple
from dataclasses import dataclass, make_dataclass

import numpy as np


@dataclass(frozen=True)
class Field:
    name: str
    width: int = 1
    unit: str = ""
    doc: str = ""


def _kind(title: str) -> str:
    return "".join(w.capitalize() for w in title.replace("-", " ").split() if w.isidentifier()) or "Block"


def _offsets(title: str, names: list[str], starts: list[int]):
    bad = [n for n in names if not n.isidentifier() or keyword.iskeyword(n) or n.startswith("_")]
    if bad:
        raise ValueError(f"{title}: field names must be identifiers not starting with '_': {bad}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{title}: fields declared twice: {dup}")
    return namedtuple(_kind(title), names)(*starts)


class Block:
    """A flat vector's fields in order; `at` (offsets), `size`, `zeros()`, `pack(**values)`."""

    def __init__(self, title: str, fields: tuple[Field, ...]):
        self.title = title
        self.fields = tuple(fields)
        starts, n = [], 0
        for f in self.fields:
            if f.width < 1:
                raise ValueError(f"{title}: field {f.name!r} has width {f.width}")
            starts.append(n)
            n += f.width
        self.size = n
        self.at = _offsets(title, [f.name for f in self.fields], starts)
        self._by_name = {f.name: f for f in self.fields}
        self._record = make_dataclass(_kind(title) + "Values", [(f.name, object) for f in self.fields], frozen=True)

    def extend(self, title: str, fields: tuple[Field, ...]) -> "Block":
        """This block's fields (at the same offsets), then `fields`."""
        return Block(title, self.fields + tuple(fields))

    def width(self, name: str) -> int:
        return self._by_name[name].width

    def slice(self, name: str) -> slice:
        o = getattr(self.at, name)
        return slice(o, o + self._by_name[name].width)

    def zeros(self, *rows: int, dtype=np.float64) -> np.ndarray:
        """A zeroed vector of the block (`rows`: a table of that many rows of it, shape
        rows + (size,)), float64 unless `dtype` says otherwise."""
        return np.zeros(tuple(rows) + (self.size,), dtype=dtype)

    def pack(self, **values) -> np.ndarray:
        """The vector with every field set by name (a field of width w takes w values, any
        shape); raises ValueError naming the fields missing, unknown or of the wrong size."""
        unknown = sorted(set(values) - set(self._by_name))
        missing = [f.name for f in self.fields if f.name not in values]
        if unknown or missing:
            raise ValueError(f"{self.title}: " + "; ".join(
                s for s in (f"unknown fields {unknown}" if unknown else "",
                            f"missing fields {missing}" if missing else "") if s))
        v = np.zeros(self.size)
        for f in self.fields:
            x = np.asarray(values[f.name], dtype=float).reshape(-1)
            if x.size != f.width:
                raise ValueError(f"{self.title}: field {f.name!r} takes {f.width} values, got {x.size}")
            o = getattr(self.at, f.name)
            v[o:o + f.width] = x
        return v

    def record(self, vec: np.ndarray):
        """The values of `vec` by field name: a frozen dataclass holding a float per field of
        width 1 and a tuple of floats per wider one (comparable, printable)."""
        vals = {}
        for f in self.fields:
            o = getattr(self.at, f.name)
            vals[f.name] = float(vec[o]) if f.width == 1 else tuple(float(x) for x in vec[o:o + f.width])
        return self._record(**vals)

    def describe(self) -> list[tuple[str, int, int, str]]:
        """(name, offset, width, unit) of every field, in order."""
        return [(f.name, getattr(self.at, f.name), f.width, f.unit) for f in self.fields]


def codes(title: str, names: tuple[str, ...]):
    """The names numbered 0, 1, ... in order: a namedtuple of ints (`codes(...).name`)."""
    names = list(names)
    return _offsets(title, names, list(range(len(names))))


@dataclass(frozen=True)
class Entry:
    name: str                   # the field name kernels use
    key: str                    # the layout key: an own signal, or rx_<peer>_<signal>


class IndexTable:
    """Entries of a node's index table: `at` (each entry's position), `build(layout, node)`."""

    def __init__(self, title: str, entries: tuple[Entry, ...]):
        self.title = title
        self.entries = tuple(entries)
        self.size = len(self.entries)
        self.at = _offsets(title, [e.name for e in self.entries], list(range(self.size)))

    def extend(self, title: str, entries: tuple[Entry, ...]) -> "IndexTable":
        return IndexTable(title, self.entries + tuple(entries))

    def build(self, layout, node: str) -> np.ndarray:
        """The first column in `layout` of each entry's signal (`{me}`: node, `{other}`: the
        other master), in entry order."""
        other = {"m1": "m2", "m2": "m1"}.get(node, "")
        out = np.zeros(self.size, np.int64)
        for i, e in enumerate(self.entries):
            key = e.key.format(me=node, other=other)
            if key not in layout.index:
                raise ValueError(f"{self.title}: {node} has no signal {key!r} (entry {e.name!r})")
            out[i] = layout.start(key)
        return out


def own(*names: str) -> tuple[Entry, ...]:
    """Entries for own signals, each named as the signal."""
    return tuple(Entry(n, n) for n in names)
