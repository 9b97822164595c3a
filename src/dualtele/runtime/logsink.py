"""A node process's log: every line to its stderr (the launcher's pipe, or a terminal) and to
`<node>.log` in the run folder, each written by a thread of its own.

Logging never blocks or kills a node: the loop (and the Zenoh threads) only queue a line. A
closed pipe (the launcher died, or closed its end), a pipe nobody reads any more, a full
disk: the destination concerned is given up (a pipe's last lines may then be lost, the file
keeps them) and the node goes on. The sink also stands in for `sys.stderr` / `sys.stdout`, so
click's messages, warnings and tracebacks take the same way.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

MAX_QUEUED = 10_000        # lines waiting for one destination; beyond, lines are counted, not kept


class _Drain:
    """Lines to one destination, from a thread; given up at the first failed write."""

    def __init__(self, name: str, write, flush, on_error=None) -> None:
        self.name, self._write, self._flush, self._on_error = name, write, flush, on_error
        self.q: queue.Queue = queue.Queue(MAX_QUEUED)
        self.error: str | None = None
        self.dropped = 0
        self.idle = threading.Event()
        self.idle.set()
        self.t = threading.Thread(target=self._run, name=f"log-{name}", daemon=True)
        self.t.start()

    def put(self, text: str) -> None:
        if self.error is not None:
            return
        self.idle.clear()
        try:
            self.q.put_nowait(text)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            text = self.q.get()
            if text is None:
                return
            if self.error is None:
                try:
                    self._write(text)
                    if self.q.empty():
                        self._flush()
                except (OSError, ValueError) as e:     # EPIPE, EIO, ENOSPC; ValueError: a closed file
                    self.error = f"{self.name}: {getattr(e, 'strerror', None) or e}"
                    if self._on_error is not None:
                        self._on_error(self.error)
            if self.q.empty():
                self.idle.set()

    def drain(self, timeout: float) -> bool:
        """Wait until everything queued is written (or the timeout)."""
        return self.idle.wait(timeout)


class LogSink:
    """`sink(line)` logs a line; `sink.write(text)` / `flush()` make it a text stream."""

    def __init__(self, stream=None, path: Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.drains: list[_Drain] = []
        self._lock = threading.Lock()
        self._partial = ""
        self._fh = None
        self._file: _Drain | None = None
        if self.path is not None:
            try:
                self._fh = open(self.path, "w", encoding="utf-8")
            except OSError:
                self._fh = None          # no log file: the stream still has every line
            if self._fh is not None:
                self._file = _Drain(self.path.name, self._fh.write, self._fh.flush)
                self.drains.append(self._file)
        if stream is not None:           # a lost pipe is said in the file, with its time
            self.drains.insert(0, _Drain("stderr", stream.write, stream.flush, self._pipe_lost))

    def _pipe_lost(self, why: str) -> None:
        if self._file is not None:
            self._file.put(f"[log] {why} at {time.strftime('%H:%M:%S')}: the log goes on in this file only\n")

    def __call__(self, line: str) -> None:
        self.write(line + "\n")

    # --- a text stream (sys.stderr / sys.stdout stand-in)
    def write(self, text: str) -> int:
        with self._lock:
            for d in self.drains:
                d.put(text)
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False

    @property
    def encoding(self) -> str:
        return "utf-8"

    def fileno(self) -> int:             # some libraries ask; there is no single descriptor
        raise OSError("a log sink has no file descriptor")

    def problems(self) -> list[str]:
        """Destinations given up, and lines not kept (for the node's stats)."""
        out = [d.error for d in self.drains if d.error]
        out += [f"{d.name}: {d.dropped} lines not kept (queue full)" for d in self.drains if d.dropped]
        return out

    def close(self, timeout: float = 1.0) -> None:
        """Write what is queued: the pipe first for at most a third of `timeout` (a pipe nobody
        reads must not hold the file's lines back), then the file."""
        end = time.monotonic() + timeout
        for d in self.drains:            # stderr (if any) comes first
            left = max(0.0, end - time.monotonic())
            d.drain(left / 3 if d.name == "stderr" else left)
        for d in self.drains:
            try:
                d.q.put_nowait(None)
            except queue.Full:
                pass
        if self._fh is not None:
            for d in self.drains:
                if d.name != "stderr":
                    d.t.join(max(0.0, end - time.monotonic()))
            try:
                self._fh.close()
            except OSError:
                pass
            self._fh = None
