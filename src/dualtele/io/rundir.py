"""The run folder: prepared once, refused if it already holds a run, completed by metrics.json.

Layout (the same for every runner): `config.yaml` (the effective config), one time-series CSV
per node (`m1.csv`, `m2.csv`, `slave.csv`) with `columns.json` (names and units),
`metrics.json` (written last: its presence marks a complete run) and `figures/`.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

RUN_MARKERS = ("metrics.json", "config.yaml", "m1.csv", "m2.csv", "slave.csv")


class OutputError(Exception):
    """The output folder cannot be used; the message says why."""


def prepare_run_dir(out: Path, overwrite: bool = False) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any((out / m).exists() for m in RUN_MARKERS):
        if not overwrite:
            raise OutputError(f"{out}: already holds a run; choose another folder or pass --overwrite")
        for m in RUN_MARKERS:
            p = out / m
            if p.exists():
                p.unlink()
        for extra in ("figures",):
            shutil.rmtree(out / extra, ignore_errors=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"{out}: cannot write there ({e.strerror})") from None
    return out


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(o):
    import numpy as np
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
