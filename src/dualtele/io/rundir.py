"""The run folder: prepared once, refused if it already holds a run, completed by metrics.json.

Layout (the same for every runner): `config.yaml` (the effective config), one time-series CSV
per node (`m1.csv`, `m2.csv`, `slave.csv`) with `columns.json` (names and units),
`metrics.json` (written last: its presence marks a run that was reported; `runner.complete`
says whether every node ran to its end) and `figures/`; the node processes add
`<node>.stats.json` and `<node>.log`, Rerun `<node>.rrd`. Hidden files are temporaries.

`--overwrite` never deletes a previous run before the new one has started: `PreviousRun`
moves the old run's files into a hidden folder (`.previous-run`, a rename: no copy, no
space), which is removed once the new run has started and moved back if the start fails.
A set-aside whose owner died (SIGKILL) is settled by the next command in the folder
(`recover`): removed if the new run had started, else moved back.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import shutil
from pathlib import Path

NODE_FILES = ("m1", "m2", "slave")
# a folder holding any of these holds a run (a node's log, or its .rrd, alone is the trace of a
# failed start: a node opens them before it waits for its peers)
RUN_MARKERS = ("metrics.json", "channels.json", "config.yaml", *(f"{n}.{e}" for n in NODE_FILES for e in ("csv", "stats.json")))
# what a run folder may hold (every runner's outputs; hidden files are temporaries)
RUN_ENTRY = re.compile(r"^(\..*|metrics\.json|channels\.json|config\.yaml|columns\.json|figures|"
                       r"(m1|m2|slave)\.(csv|stats\.json|rrd|rerun\.json|log))$")
BACKUP = ".previous-run"


class OutputError(Exception):
    """The output folder cannot be used; the message says why."""


def foreign_entries(out: Path) -> list[str]:
    """Entries of `out` that no run writes (empty if `out` is missing or not a folder)."""
    try:
        return sorted(p.name for p in Path(out).iterdir() if not RUN_ENTRY.match(p.name))
    except OSError:
        return []


def run_entries(out: Path) -> list[Path]:
    """The run's own (not hidden) entries in `out`."""
    try:
        return sorted(p for p in Path(out).iterdir() if RUN_ENTRY.match(p.name) and not p.name.startswith("."))
    except OSError:
        return []


def holds_run(out: Path) -> bool:
    return any((Path(out) / m).exists() for m in RUN_MARKERS)


def refuse_foreign(out: Path, overwrite: bool) -> None:
    """A folder holding other files than a run's is refused without --overwrite (a typo in
    --out must not scatter a run among someone's files)."""
    other = foreign_entries(out)
    if other and not overwrite:
        raise OutputError(f"{out}: not empty and holds no run ({', '.join(other[:3])}"
                          f"{', ...' if len(other) > 3 else ''}); choose a new or empty folder, "
                          f"or pass --overwrite to write the run among these files")


def check_writable(out: Path) -> None:
    """Create `out` if needed and prove a file can be written there (OutputError if not)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"{out}: cannot write there ({e.strerror})") from None


def check_run_dir(out: Path, overwrite: bool = False) -> Path:
    """Refuse a folder that cannot take a new run (OutputError); settle a stale set-aside first."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    recover(out)
    refuse_foreign(out, overwrite)
    if holds_run(out) and not overwrite:
        raise OutputError(f"{out}: already holds a run; choose another folder or pass --overwrite")
    return out


def prepare_run_dir(out: Path, overwrite: bool = False) -> tuple[Path, "PreviousRun | None"]:
    """Check `out` and make room for a new run: an earlier run (with `overwrite`) is set aside,
    not deleted; the caller discards it once the new run has started, or restores it."""
    out = check_run_dir(out, overwrite)
    check_writable(out)
    return out, (PreviousRun.set_aside(out) if overwrite else None)


class PreviousRun:
    """An earlier run's files, moved into `<out>/.previous-run` while a new run starts. The
    owner holds an flock on it; the kernel lets go of the lock when the owner dies, however,
    which is how `recover` tells a set-aside in use from a stale one."""

    def __init__(self, out: Path, fd: int):
        self.out, self.dir, self._fd = Path(out), Path(out) / BACKUP, fd

    @classmethod
    def set_aside(cls, out: Path) -> "PreviousRun | None":
        out = Path(out)
        entries = run_entries(out)
        if not entries:
            return None
        d = out / BACKUP
        if d.exists():       # recover() left it: its owner is alive
            raise OutputError(f"{out}: another command is replacing the run there ({d} is in use); wait for it "
                              f"or choose another folder")
        try:
            d.mkdir()
            fd = os.open(d / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)
            for p in entries:
                os.rename(p, d / p.name)
        except OSError as e:
            raise OutputError(f"{out}: cannot set the earlier run aside ({e.strerror})") from None
        return cls(out, fd)

    def discard(self) -> None:
        """The new run has started: the earlier one goes."""
        shutil.rmtree(self.dir, ignore_errors=True)
        self._unlock()

    def restore(self) -> None:
        """The new run did not start: remove what its start left, move the earlier run back."""
        _restore(self.out)
        self._unlock()

    def _unlock(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _restore(out: Path) -> None:
    d = out / BACKUP
    for p in run_entries(out):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    for p in d.iterdir():
        if p.name != ".lock":
            os.rename(p, out / p.name)
    shutil.rmtree(d, ignore_errors=True)


def recover(out: Path) -> str | None:
    """Settle a set-aside whose owner died: removed if the new run had started (its CSVs are
    there), moved back otherwise. Returns what was done (None: nothing to do, or its owner
    still runs)."""
    d = Path(out) / BACKUP
    if not d.is_dir():
        return None
    try:
        fd = os.open(d / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return None                      # its owner is alive and starting a run
        if any((Path(out) / f"{n}.csv").exists() for n in NODE_FILES):
            shutil.rmtree(d, ignore_errors=True)
            return f"{out}: removed the earlier run that an interrupted --overwrite had set aside (the new run had started)"
        try:
            _restore(Path(out))
        except OSError as e:
            raise OutputError(f"{out}: cannot restore the earlier run set aside in {d} ({e.strerror})") from None
        return f"{out}: restored the earlier run that an interrupted --overwrite had set aside"
    finally:
        os.close(fd)


def write_text_atomic(path: Path, text: str) -> None:
    """`path` holds the whole text or is left as it was (never a torn file, e.g. on a full disk)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)          # e.g. a full disk: no half-written file left behind
        raise OSError(e.errno, e.strerror, str(path)) from None     # named after the file meant


def write_json_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o):
    import numpy as np
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class SpaceReserve:
    """Some disk space held from the start of a run, given back when a full disk stops the run,
    so that the run's small closing files (a node's stats, the merged metrics) can still be
    written. The space is an anonymous file (O_TMPFILE, or a file unlinked at once where that
    is not supported): it has no name in the folder, and the kernel frees it when the holder
    closes it or dies, SIGKILL included. Best effort: a folder that cannot spare it gets none.
    `path` names the folder (and a named reserve an older version may have left there)."""

    def __init__(self, path: Path, nbytes: int):
        self.path = Path(path)
        self.held = False
        self._fd: int | None = None
        try:
            self.path.unlink()                         # a named one left by an older version
        except OSError:
            pass
        try:
            fd = os.open(self.path.parent, os.O_TMPFILE | os.O_WRONLY, 0o600)
        except (OSError, AttributeError):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                os.unlink(self.path)
            except OSError:
                return
        self._fd = fd
        try:
            try:
                os.posix_fallocate(fd, 0, nbytes)
            except OSError as e:
                if e.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                os.write(fd, bytes(nbytes))            # no fallocate here: real blocks
            self.held = True
        except OSError:
            self.release()

    def release(self) -> None:
        self.held = False
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
