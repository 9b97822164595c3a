"""A CSV file written in chunks by a thread of its own, that never ends in a partial row.

`put(block)` hands a block of rows (a 2-D float array, never changed afterwards) to the
writer thread, which formats it with pyarrow's CSV writer (without holding the interpreter
lock; values in their shortest exact form, so a file reads back bit for bit) and writes it
with plain `os.write` calls. When a write fails (a full disk, a quota, an I/O error), the
file is cut back to the end of its last complete row, the error is kept (`error`, a message
naming the file: "disk full writing <file>") and `failed` is set; later blocks are not
written. The owner (the recorder) polls `error` and decides what to do (a node stops its run).
"""

from __future__ import annotations

import errno
import os
import queue
import threading
from pathlib import Path
from typing import Callable

import numpy as np


def write_problem(path: Path, e: OSError) -> str:
    """The message of a failed write, naming the file."""
    if e.errno == errno.ENOSPC:
        return f"disk full writing {path}"
    if e.errno == errno.EDQUOT:
        return f"disk quota exceeded writing {path}"
    return f"cannot write {path}: {e.strerror or e}"


class ChunkWriter:
    """`names`: the header; `on_done(block)` is called (on the writer thread) with the
    `recycle` array of every block once it is written or dropped, so its owner can reuse it."""

    def __init__(self, path: Path, names, on_done: Callable[[np.ndarray], None] | None = None):
        self.path = Path(path)
        self.names = list(names)
        self.on_done = on_done
        self.error: str | None = None
        self.failed = threading.Event()
        self.rows_written = 0               # complete rows on disk
        self.rows_put = 0                   # rows handed over (counted by the owner's thread)
        self.rows_done = 0                  # ... of which written or dropped (by the writer thread)
        self.rows_dropped = 0               # rows handed over after a failure
        head = (",".join(self.names) + "\n").encode()
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as e:
            raise OSError(e.errno, write_problem(self.path, e)) from None
        self._size = 0                      # bytes on disk, always the end of a complete line
        if not self._write(head, rows=0):
            os.close(self._fd)
            raise OSError(errno.EIO, self.error)
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f"csv-{self.path.stem}", daemon=True)
        self._thread.start()

    def put(self, block: np.ndarray, recycle: np.ndarray | None = None) -> None:
        self.rows_put += len(block)
        self._q.put((block, recycle))

    @property
    def rows_pending(self) -> int:
        """Rows handed over and not yet written (or dropped)."""
        return self.rows_put - self.rows_done

    def _run(self) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        opts = pacsv.WriteOptions(include_header=False)
        while True:
            item = self._q.get()
            if item is None:
                return
            block, recycle = item
            n = len(block)
            if n and self.error is None:
                try:
                    cols = np.ascontiguousarray(block.T)
                    batch = pa.RecordBatch.from_arrays([pa.array(c) for c in cols], names=self.names)
                    out = pa.BufferOutputStream()
                    pacsv.write_csv(batch, out, opts)
                    self._write(out.getvalue().to_pybytes(), rows=n)
                except Exception as e:      # noqa: BLE001 - any failure ends the file, with a message
                    if self.error is None:
                        self.error = f"cannot write {self.path}: {e}"
                        self.failed.set()
            if self.error is not None:
                self.rows_dropped += n
            self.rows_done += n
            if recycle is not None and self.on_done is not None:
                self.on_done(recycle)

    def _write(self, data: bytes, rows: int) -> bool:
        """Write all of `data` (whole lines); on failure cut the file back to its last complete
        line and keep the error. True if everything was written."""
        view = memoryview(data)
        done = 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])
        except OSError as e:
            keep = bytes(view[:done]).rfind(b"\n") + 1      # the complete lines that made it
            try:
                os.ftruncate(self._fd, self._size + keep)
            except OSError:
                pass
            self._size += keep
            self.rows_written += bytes(view[:keep]).count(b"\n") if rows else 0
            self.error = write_problem(self.path, e)
            self.failed.set()
            return False
        self._size += len(view)
        self.rows_written += rows
        return True

    def close(self) -> None:
        """Write what was handed over, stop the thread, close the file (idempotent)."""
        if self._fd is None:
            return
        self._q.put(None)
        self._thread.join()
        try:
            os.close(self._fd)
        except OSError as e:
            self.error = self.error or write_problem(self.path, e)
        self._fd = None
