"""Per-node time series: a fixed column schema (names and units) and a recorder.

Vector signals are stored as `<name>_x`, `<name>_y` (task axes) or `<name>_1`, `<name>_2`
(joints); a row is the node's signal vector (topology.py). The recorder keeps rows in memory
(the lock-step runner) and/or streams them to CSV in chunks (header first) from a writer
thread with a bounded buffer (the node processes), so a run stopped early keeps every row
written so far, a long run needs no more memory than a short one, and a full disk ends the
file with its last complete row.
"""

from __future__ import annotations

import queue
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualtele.csvtable import read_timeseries  # noqa: F401 (the reader, kept importable from here)
from dualtele.io.chunkwriter import ChunkWriter
from dualtele.topology import AXES, layout

FLUSH_S = 0.2              # a node process hands its rows to the CSV writer this often (experiment time)


@dataclass(frozen=True)
class Columns:
    """A node's recorded columns: names, units and where each signal sits (topology.py)."""
    names: tuple[str, ...]
    units: tuple[str, ...]
    slices: dict
    scheme: str = "paper"       # the scheme whose declaration laid them out

    @classmethod
    def of(cls, node: str, scheme: str = "paper") -> "Columns":
        lay = layout(node, scheme)
        return cls(lay.names, lay.units, lay.index, scheme)

    def __len__(self) -> int:
        return len(self.names)

    def schema(self) -> dict[str, str]:
        return dict(zip(self.names, self.units))


class RecordError(OSError):
    """A time-series file could not be written (the message names the file and why)."""


MAX_PENDING_S = 10.0       # rows of this much run time waiting for the disk: the recorder waits for a block
STALL_S = 1.0              # ... at most this long; then the disk cannot keep up (a write failure)


class Recorder:
    """A node's rows, kept in memory (`keep`: the lock-step runner's `RunResult.data`) and/or
    streamed to CSV (`path`) in chunks of `chunk_rows` by a writer thread (io/chunkwriter.py).

    keep: one buffer of `capacity` rows, allocated zeroed (the pages are only committed as
    rows fill them) and doubled if the run outgrows it; with a path, its rows are handed to the
    writer as views. Stream only (`keep=False`, the node processes): rows go into blocks of
    `chunk_rows`; a full block goes to the writer and comes back for reuse once written, so the
    memory is a few blocks whatever the run's length. If the writer falls behind by more than
    `max_pending_s` of rows (`row_s` apart), `append` waits for a block to come back, up to
    STALL_S; longer counts as a write failure (the disk cannot keep up).

    The newest row stays in memory until the next one comes, so `truncate` can still take
    back the rows of a tick interrupted half-way through its nodes. A write failure is kept in
    `error` ("disk full writing <file>"): from then on rows are counted (`dropped`) but not
    kept, and `flush` / `close` raise `RecordError`; the file ends with its last complete row."""

    def __init__(self, columns: Columns, capacity: int = 0, path: Path | None = None, chunk_rows: int = 1000,
                 keep: bool = True, row_s: float | None = None, max_pending_s: float = MAX_PENDING_S):
        if not keep and path is None:
            raise ValueError("a recorder that keeps nothing needs a path")
        self.columns = columns
        self.keep = keep
        self.path = path
        self.chunk_rows = max(1, chunk_rows)
        width = len(columns)
        rows = max(capacity, 1) if keep else self.chunk_rows
        self.buf = np.zeros((rows, width))
        self.n = 0                # rows in buf
        self.total = 0            # rows appended (and kept)
        self.dropped = 0          # rows appended after a failure (not kept)
        self._queued = 0          # rows of buf handed to the writer
        self._error: str | None = None
        self._free: queue.SimpleQueue = queue.SimpleQueue()      # blocks back from the writer
        self._blocks = 1
        pending = (max_pending_s / row_s) if row_s else 10 * self.chunk_rows
        self._max_blocks = max(4, int(np.ceil(pending / self.chunk_rows)) + 1)
        self._w: ChunkWriter | None = None
        if path is not None:
            try:
                self._w = ChunkWriter(path, columns.names, on_done=self._free.put)
            except OSError as e:
                raise RecordError(e.strerror) from None

    @property
    def error(self) -> str | None:
        """Why the file could not be written (None while all is well)."""
        if self._error is None and self._w is not None:
            self._error = self._w.error
        return self._error

    @property
    def rows_written(self) -> int:
        """Complete rows on disk so far."""
        return self._w.rows_written if self._w is not None else 0

    def append(self, row: np.ndarray) -> None:
        if self._error is not None or (self._w is not None and self._w.error is not None):
            self._error = self._error or self._w.error
            self.dropped += 1
            return
        if self.n == len(self.buf):
            if self.keep:                                # grows only if the capacity was too small
                self.buf = np.concatenate([self.buf, np.zeros_like(self.buf)])
            elif not self._next_block():
                self.dropped += 1
                return
        self.buf[self.n] = row
        self.n += 1
        self.total += 1
        if self.keep and self._w is not None and self.n - 1 - self._queued >= self.chunk_rows:
            self.flush(upto=self.n - 1)

    def extend(self, rows: np.ndarray) -> None:
        """Append the rows of a 2-D block, as `append` row by row (a kept buffer: block copies)."""
        if not self.keep or self.error is not None:
            for r in rows:
                self.append(r)
            return
        i = 0
        while i < len(rows):
            if self.n == len(self.buf):                  # grows only if the capacity was too small
                self.buf = np.concatenate([self.buf, np.zeros_like(self.buf)])
            m = min(len(rows) - i, len(self.buf) - self.n)
            self.buf[self.n:self.n + m] = rows[i:i + m]
            self.n += m
            self.total += m
            i += m
            if self._w is not None and self.n - 1 - self._queued >= self.chunk_rows:
                self.flush(upto=self.n - 1)

    def _next_block(self) -> bool:
        """Stream only: hand the full block to the writer, continue in a free one."""
        self._w.put(self.buf[self._queued:self.n], recycle=self.buf)
        try:
            self.buf = self._free.get_nowait()
        except queue.Empty:
            if self._blocks < self._max_blocks:
                self.buf = np.empty_like(self.buf)
                self._blocks += 1
            else:                                        # the writer is far behind: wait a little
                try:
                    self.buf = self._free.get(timeout=STALL_S)
                except queue.Empty:
                    self._error = f"cannot keep up writing {self.path}: {self._w.rows_pending} rows waiting for the disk"
                    return False
        self.n = self._queued = 0
        return True

    def flush(self, upto: int | None = None) -> None:
        """Hand rows up to `upto` (default: all) of the buffer to the writer."""
        if self.error:
            raise RecordError(self.error)
        end = self.n if upto is None else upto
        if self._w is not None and end > self._queued:
            self._w.put(self.buf[self._queued:end])      # the buffer's rows below n never change
            self._queued = end

    def truncate(self, n_rows: int) -> None:
        """Forget rows from `n_rows` on (counted from the first row; e.g. the half-filled rows of
        an interrupted tick); rows already handed to the writer stay."""
        base = self.total - self.n
        self.n = min(self.n, max(n_rows - base, self._queued))
        self.total = base + self.n

    def close(self) -> None:
        """Write every row and close the file (waits for the writer); raise RecordError if the
        file could not be written completely."""
        if self._w is None:
            return
        try:
            if not self.error:
                self.flush()
        finally:
            self._w.close()
        if self.error:
            raise RecordError(self.error)

    def held_bytes(self) -> int:
        """Memory held for rows: the buffer (keep) or every block (stream only)."""
        return self.buf.nbytes * (1 if self.keep else self._blocks)

    def data(self) -> dict[str, np.ndarray]:
        """Column name -> values (kept rows only; `keep` recorders)."""
        if not self.keep:
            raise RuntimeError("this recorder streams its rows to disk and keeps none: read the file")
        arr = self.buf[: self.n]
        return {name: arr[:, i] for i, name in enumerate(self.columns.names)}


def vec(data: dict[str, np.ndarray], name: str, sfx: tuple[str, ...] = AXES) -> np.ndarray:
    """(n, len(sfx)) array of a vector signal from a column dict."""
    return np.stack([data[f"{name}_{s}"] for s in sfx], axis=1)
