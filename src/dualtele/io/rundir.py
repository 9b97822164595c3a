"""The run folder: prepared once, refused if it already holds a run, completed by metrics.json.

Layout (the same for every runner): `config.yaml` (the effective config), one time-series CSV
per node (`m1.csv`, `m2.csv`, `slave.csv`) with `columns.json` (names and units),
`metrics.json` (written last: its presence marks a complete run) and `figures/`.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
from pathlib import Path

RUN_MARKERS = ("metrics.json", "channels.json", "config.yaml", "m1.csv", "m2.csv", "slave.csv")
# what a run folder may hold (every runner's outputs; hidden files are temporaries)
RUN_ENTRY = re.compile(r"^(\..*|metrics\.json|channels\.json|config\.yaml|columns\.json|figures|"
                       r"(m1|m2|slave)\.(csv|stats\.json|rrd|rerun\.json|log))$")


class OutputError(Exception):
    """The output folder cannot be used; the message says why."""


def foreign_entries(out: Path) -> list[str]:
    """Entries of `out` that no run writes (empty if `out` is missing or not a folder)."""
    try:
        return sorted(p.name for p in Path(out).iterdir() if not RUN_ENTRY.match(p.name))
    except OSError:
        return []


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


def prepare_run_dir(out: Path, overwrite: bool = False) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    refuse_foreign(out, overwrite)
    if out.is_dir() and any((out / m).exists() for m in RUN_MARKERS):
        if not overwrite:
            raise OutputError(f"{out}: already holds a run; choose another folder or pass --overwrite")
        for m in RUN_MARKERS:
            p = out / m
            if p.exists():
                p.unlink()
        for extra in ("figures",):
            shutil.rmtree(out / extra, ignore_errors=True)
    check_writable(out)
    return out


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)          # e.g. a full disk: no half-written file left behind
        raise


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
    """A hidden file holding some disk space from the start of a run, given back when a full
    disk stops the run, so that the run's small closing files (a node's stats, the merged
    metrics) can still be written. Best effort: a folder that cannot spare it gets none."""

    def __init__(self, path: Path, nbytes: int):
        self.path = Path(path)
        self.held = False
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        except OSError:
            return
        try:
            try:
                os.posix_fallocate(fd, 0, nbytes)
            except OSError as e:
                if e.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                os.write(fd, bytes(nbytes))            # no fallocate here: real blocks
            self.held = True
        except OSError:
            pass
        finally:
            os.close(fd)
        if not self.held:
            self.release()

    def release(self) -> None:
        self.held = False
        try:
            self.path.unlink()
        except OSError:
            pass
