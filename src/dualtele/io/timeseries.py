"""Per-node time series: a fixed column schema (names and units) and a recorder.

Vector signals are stored as `<name>_x`, `<name>_y` (task axes) or `<name>_1`, `<name>_2`
(joints). The recorder appends rows to a preallocated buffer and, when given a path, writes
them to CSV in chunks (header first), so a run stopped early keeps every row written so far.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

AXES = ("x", "y")


@dataclass(frozen=True)
class Columns:
    names: tuple[str, ...]
    units: tuple[str, ...]
    slices: dict

    @classmethod
    def build(cls, spec: list[tuple[str, int, str]], suffixes: dict[str, tuple[str, ...]] | None = None) -> "Columns":
        names, units, slices = [], [], {}
        for name, width, unit in spec:
            start = len(names)
            if width == 1:
                names.append(name)
                units.append(unit)
            else:
                sfx = (suffixes or {}).get(name, AXES if width == 2 else tuple(str(i + 1) for i in range(width)))
                for s in sfx:
                    names.append(f"{name}_{s}")
                    units.append(unit)
            slices[name] = slice(start, len(names)) if width > 1 else start
        return cls(tuple(names), tuple(units), slices)

    def __len__(self) -> int:
        return len(self.names)

    def schema(self) -> dict[str, str]:
        return dict(zip(self.names, self.units))


class Recorder:
    def __init__(self, columns: Columns, capacity: int, path: Path | None = None, flush_every: int = 1000):
        self.columns = columns
        self.buf = np.full((max(capacity, 1), len(columns)), np.nan)
        self.n = 0                # rows in buf
        self.total = 0            # rows ever appended
        self._written = 0         # rows of buf already on disk
        self.path = path
        self.flush_every = flush_every
        self._fh = None
        if path is not None:
            self._fh = open(path, "w", newline="")
            self._fh.write(",".join(columns.names) + "\n")
            self._fh.flush()

    def next_row(self) -> np.ndarray:
        """A view of the next row to fill (written when the next row is asked for or at flush)."""
        if self.n == len(self.buf):           # grows only if the capacity was too small
            self.buf = np.concatenate([self.buf, np.full_like(self.buf, np.nan)])
        row = self.buf[self.n]
        self.n += 1
        self.total += 1
        if self._fh is not None and self.n - self._written >= self.flush_every:
            self.flush(upto=self.n - 1)
        return row

    def flush(self, upto: int | None = None) -> None:
        if self._fh is None:
            return
        end = self.n if upto is None else upto
        if end > self._written:
            s = io.StringIO()
            np.savetxt(s, self.buf[self._written:end], delimiter=",", fmt="%.10g")
            self._fh.write(s.getvalue())
            self._fh.flush()
            self._written = end

    def truncate(self, n_rows: int) -> None:
        """Forget rows from `n_rows` on (e.g. the half-filled rows of an interrupted tick)."""
        self.n = min(self.n, max(n_rows, self._written))

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None

    def data(self) -> dict[str, np.ndarray]:
        """Column name -> values (kept rows only)."""
        arr = self.buf[: self.n]
        return {name: arr[:, i] for i, name in enumerate(self.columns.names)}


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    """Read a node's CSV back (header row, then float rows; a torn last line is ignored)."""
    with open(path, newline="") as fh:
        header = next(csv.reader([fh.readline()]))
        rows = []
        for line in fh:
            parts = line.rstrip("\n").split(",")
            if len(parts) != len(header):
                continue
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                continue
    arr = np.array(rows, dtype=float).reshape(-1, len(header))
    return {h: arr[:, i] for i, h in enumerate(header)}


def vec(data: dict[str, np.ndarray], name: str, sfx: tuple[str, ...] = AXES) -> np.ndarray:
    """(n, len(sfx)) array of a vector signal from a column dict."""
    return np.stack([data[f"{name}_{s}"] for s in sfx], axis=1)
