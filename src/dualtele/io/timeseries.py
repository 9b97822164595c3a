"""Per-node time series: a fixed column schema (names and units) and a recorder.

Vector signals are stored as `<name>_x`, `<name>_y` (task axes) or `<name>_1`, `<name>_2`
(joints); a row is the node's signal vector (topology.py). The recorder appends rows to a
preallocated buffer and, when given a path, writes them to CSV in chunks (header first) from a
writer thread, so a run stopped early keeps every row written so far.
"""

from __future__ import annotations

import csv
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

AXES = ("x", "y")
FLUSH_S = 0.2              # a node process hands its rows to the CSV writer this often (experiment time)


@dataclass(frozen=True)
class Columns:
    """A node's recorded columns: names, units and where each signal sits (topology.py)."""
    names: tuple[str, ...]
    units: tuple[str, ...]
    slices: dict

    @classmethod
    def of(cls, node: str, scheme: str = "paper") -> "Columns":
        from dualtele.topology import layout
        lay = layout(node, scheme)
        return cls(lay.names, lay.units, lay.index)

    def __len__(self) -> int:
        return len(self.names)

    def schema(self) -> dict[str, str]:
        return dict(zip(self.names, self.units))


class RecordError(OSError):
    """A time-series file could not be written (the message names the file and why)."""


class Recorder:
    """Rows in a preallocated buffer and, with a path, on disk as CSV: the header at once,
    then chunks of `chunk_rows` rows written by a thread of the recorder's own with pyarrow's
    CSV writer, which formats without holding the interpreter lock (numpy's savetxt held it
    ~0.5 µs per value, stalling the loop's thread). Values are written in their shortest
    exact form, so a file reads back bit for bit. The newest row stays in memory until the
    next one comes, so `truncate` can still take back the rows of a tick interrupted half-way
    through its nodes. A write failure is kept and raised (`RecordError`) by the next
    `append`, `flush` or `close`."""

    def __init__(self, columns: Columns, capacity: int, path: Path | None = None, chunk_rows: int = 1000):
        self.columns = columns
        self.buf = np.full((max(capacity, 1), len(columns)), np.nan)
        self.n = 0                # rows in buf
        self.total = 0            # rows ever appended
        self._queued = 0          # rows of buf handed to the writer
        self.path = path
        self.chunk_rows = max(1, chunk_rows)
        self.error: str | None = None
        self._fh = None
        self._q: queue.SimpleQueue | None = None
        if path is not None:
            try:
                self._fh = open(path, "wb")
                self._fh.write((",".join(columns.names) + "\n").encode())
                self._fh.flush()
            except OSError as e:
                raise RecordError(f"cannot write {path}: {e.strerror}") from None
            self._q = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._writer, name=f"csv-{Path(path).stem}", daemon=True)
            self._thread.start()

    def append(self, row: np.ndarray) -> None:
        if self.n == len(self.buf):           # grows only if the capacity was too small
            self.buf = np.concatenate([self.buf, np.full_like(self.buf, np.nan)])
        self.buf[self.n] = row
        self.n += 1
        self.total += 1
        if self._q is not None and self.n - 1 - self._queued >= self.chunk_rows:
            self.flush(upto=self.n - 1)

    def flush(self, upto: int | None = None) -> None:
        """Hand rows up to `upto` (default: all) to the writer."""
        if self.error:
            raise RecordError(self.error)
        end = self.n if upto is None else upto
        if self._q is not None and end > self._queued:
            self._q.put(self.buf[self._queued:end])      # the buffer's rows below n never change
            self._queued = end

    def _writer(self) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        opts = pacsv.WriteOptions(include_header=False)
        names = list(self.columns.names)
        while True:
            block = self._q.get()
            if block is None:
                return
            if self.error:
                continue
            try:
                cols = np.ascontiguousarray(block.T)
                batch = pa.RecordBatch.from_arrays([pa.array(c) for c in cols], names=names)
                out = pa.BufferOutputStream()
                pacsv.write_csv(batch, out, opts)
                self._fh.write(out.getvalue())
                self._fh.flush()
            except OSError as e:
                self.error = f"cannot write {self.path}: {e.strerror}"

    def truncate(self, n_rows: int) -> None:
        """Forget rows from `n_rows` on (e.g. the half-filled rows of an interrupted tick)."""
        self.n = min(self.n, max(n_rows, self._queued))

    def close(self) -> None:
        """Write every row and close the file (waits for the writer)."""
        if self._fh is None:
            return
        try:
            self.flush()
        finally:
            self._q.put(None)
            self._thread.join()
            try:
                self._fh.close()
            except OSError as e:
                self.error = self.error or f"cannot write {self.path}: {e.strerror}"
            self._fh = None
        if self.error:
            raise RecordError(self.error)

    def data(self) -> dict[str, np.ndarray]:
        """Column name -> values (kept rows only)."""
        arr = self.buf[: self.n]
        return {name: arr[:, i] for i, name in enumerate(self.columns.names)}


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    """Read a node's CSV back (header row, then float rows). A torn last line (a writer
    stopped mid-row: the file does not end with a newline) is ignored."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    raw = Path(path).read_bytes()
    head, _, body = raw.partition(b"\n")
    names = next(csv.reader([head.decode()]))
    body = body[:body.rfind(b"\n") + 1]
    if not body:
        return {h: np.zeros(0) for h in names}
    t = pacsv.read_csv(pa.py_buffer(body), pacsv.ReadOptions(column_names=names),
                       convert_options=pacsv.ConvertOptions(column_types={h: pa.float64() for h in names}))
    return {h: t.column(h).to_numpy() for h in names}


def vec(data: dict[str, np.ndarray], name: str, sfx: tuple[str, ...] = AXES) -> np.ndarray:
    """(n, len(sfx)) array of a vector signal from a column dict."""
    return np.stack([data[f"{name}_{s}"] for s in sfx], axis=1)
