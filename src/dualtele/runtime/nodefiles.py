"""A node process's files in the run folder: checked when the node is made, written only at the
agreed start, so a start that fails (a peer that never comes, a signal while waiting, another
experiment on the session) leaves nothing but the node's log, nothing that blocks a retry."""

from __future__ import annotations

from pathlib import Path

from dualtele.config import Experiment
from dualtele.io.chunkwriter import write_problem
from dualtele.io.rundir import OutputError, recover, write_text_atomic
from dualtele.io.timeseries import FLUSH_S, Columns, RecordError, Recorder


def node_files(out: Path, node: str) -> list[Path]:
    return [out / f"{node}.csv", out / f"{node}.stats.json"]


def prepare_node_outputs(out: Path, node: str, overwrite: bool) -> Path:
    """The run folder may hold the other nodes' files; refuse only our own (or a reported run).
    Nothing is written or deleted here (a stale set-aside of --overwrite is settled first)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    recover(out)
    mine = [p for p in node_files(out, node) + [out / "metrics.json"] if p.exists()]
    if mine and not overwrite:
        raise OutputError(f"{out}: already holds {mine[0].name}; choose another folder or pass --overwrite")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{out}: cannot write there ({e.strerror})") from None
    return out


def begin_outputs(cfg: Experiment, node: str, out: Path, overwrite: bool,
                  config_text: str) -> tuple[Recorder | None, str | None]:
    """At the agreed start (t = 0 is `start_lead` ahead, the last ~60 ms of it left): with
    --overwrite the end of this node's earlier stats and of metrics.json, then `config.yaml`
    (identical text from every node, written whole) and the node's streaming CSV recorder.
    Returns (recorder, None), or (None, what could not be written)."""
    try:
        if overwrite:
            for p in node_files(out, node)[1:] + [out / "metrics.json"]:
                p.unlink(missing_ok=True)
        write_text_atomic(out / "config.yaml", config_text)
    except OSError as e:
        return None, write_problem(out / "config.yaml", e)
    row_s = cfg.timing.Ts * cfg.output.decimate         # rows reach the file every FLUSH_S of the run
    try:
        return Recorder(Columns.of(node, cfg.scheme), 0, out / f"{node}.csv", keep=False, row_s=row_s,
                        chunk_rows=max(1, int(round(FLUSH_S / row_s)))), None
    except RecordError as e:
        return None, str(e)
