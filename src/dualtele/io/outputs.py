"""Writes a run folder (see io/rundir.py for the layout); shared by every runner."""

from __future__ import annotations

import json
from pathlib import Path

from dualtele.config import Experiment, dump_yaml
from dualtele.io.channels import CHANNELS_FILE, for_disk
from dualtele.io.chunkwriter import write_problem
from dualtele.io.rundir import prepare_run_dir, write_json_atomic, write_text_atomic
from dualtele.io.timeseries import Columns, RecordError, Recorder


class StartFailed(OSError):
    """The run folder's first files could not be written (e.g. a full disk): nothing of the
    new run is left, and an earlier run (--overwrite) is back as it was."""


class RunWriter:
    """`start()` makes the run's files; until then the folder is as it was (an earlier run
    that --overwrite replaces is only set aside, io/rundir.py)."""

    def __init__(self, cfg: Experiment, out_dir: Path, overwrite: bool = False):
        self.cfg = cfg
        self.out, self._previous = prepare_run_dir(out_dir, overwrite)
        self.recorders: dict[str, Recorder] = {}
        self.schemas: dict[str, dict] = {}

    def start(self, columns: dict[str, Columns], capacity: int) -> dict[str, Recorder]:
        """config.yaml (written whole or not at all), columns.json and one CSV per node.
        StartFailed (naming the file) if one cannot be written: then the folder is as it was."""
        try:
            write_text_atomic(self.out / "config.yaml", dump_yaml(self.cfg))
            self.schemas = {n: c.schema() for n, c in columns.items()}
            write_text_atomic(self.out / "columns.json", json.dumps(self.schemas, indent=1) + "\n")
            for n, c in columns.items():
                self.recorders[n] = Recorder(c, capacity, self.out / f"{n}.csv")
        except OSError as e:
            why = str(e) if isinstance(e, RecordError) else write_problem(Path(e.filename or self.out), e)
            self.abandon()
            raise StartFailed(why) from None
        return self.recorders

    def commit(self) -> None:
        """The run has started (its first tick ran): an earlier run set aside goes."""
        if self._previous is not None:
            self._previous.discard()
            self._previous = None

    def abandon(self) -> None:
        """The run did not start: remove what it wrote, put an earlier run back."""
        for r in self.recorders.values():
            try:
                r.close()
            except RecordError:
                pass
        names = ["config.yaml", "columns.json", *(f"{n}.{e}" for n in self.recorders for e in ("csv", "rrd", "rerun.json"))]
        for name in names:
            (self.out / name).unlink(missing_ok=True)
        if self._previous is not None:
            self._previous.restore()
            self._previous = None

    def failure(self) -> str | None:
        """Why a time series could not be written (None while all is well)."""
        return next((r.error for r in self.recorders.values() if r.error), None)

    def rows_written(self) -> dict[str, int]:
        return {n: r.rows_written for n, r in self.recorders.items()}

    def close_series(self) -> None:
        """Close every file (all of them, even when one fails); RecordError: the first failure."""
        problem = None
        for r in self.recorders.values():
            try:
                r.close()
            except RecordError as e:
                problem = problem or e
        if problem is not None:
            raise problem

    def finish(self, data: dict, metrics: dict) -> None:
        self.close_series()
        if self.cfg.output.figures:
            from dualtele.io.figures import write_figures
            from dualtele.schemes.registry import name_of
            scheme = "" if self.cfg.scheme == "paper" else f" ({name_of(self.cfg.scheme)} scheme)"
            write_figures(data, self.out / "figures", f"{self.cfg.name}{scheme}: alpha = {self.cfg.alpha}, "
                          f"d = ({self.cfg.delays.d1}, {self.cfg.delays.d2}, {self.cfg.delays.d3}) s", self.cfg.scheme)
            from dualtele.io.channel_figure import write_network_figure
            write_network_figure(metrics.get("channels", {}), self.out / "figures" / "network.png",
                                 f"{self.cfg.name}: channel delays (lock-step)", self.cfg.timing.Ts)
        flat, full = for_disk(metrics)
        write_json_atomic(self.out / CHANNELS_FILE, full)
        write_json_atomic(self.out / "metrics.json", flat)   # last: marks the run complete
