"""Writes a run folder (see io/rundir.py for the layout); shared by every runner."""

from __future__ import annotations

import json
from pathlib import Path

from dualtele.config import Experiment, dump_yaml
from dualtele.io.rundir import prepare_run_dir, write_json_atomic
from dualtele.io.timeseries import Columns, RecordError, Recorder


class RunWriter:
    def __init__(self, cfg: Experiment, out_dir: Path, overwrite: bool = False):
        self.cfg = cfg
        self.out = prepare_run_dir(out_dir, overwrite)
        (self.out / "config.yaml").write_text(dump_yaml(cfg))
        self.recorders: dict[str, Recorder] = {}
        self.schemas: dict[str, dict] = {}

    def recorder(self, node: str, columns: Columns, capacity: int) -> Recorder:
        r = Recorder(columns, capacity, self.out / f"{node}.csv")
        self.recorders[node] = r
        self.schemas[node] = columns.schema()
        (self.out / "columns.json").write_text(json.dumps(self.schemas, indent=1) + "\n")
        return r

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
            scheme = "" if self.cfg.scheme == "paper" else f" ({self.cfg.scheme} scheme)"
            write_figures(data, self.out / "figures", f"{self.cfg.name}{scheme}: alpha = {self.cfg.alpha}, "
                          f"d = ({self.cfg.delays.d1}, {self.cfg.delays.d2}, {self.cfg.delays.d3}) s")
            from dualtele.io.channel_figure import write_network_figure
            write_network_figure(metrics.get("channels", {}), self.out / "figures" / "network.png",
                                 f"{self.cfg.name}: channel delays (lock-step)", self.cfg.timing.Ts)
        from dualtele.io.channels import CHANNELS_FILE, for_disk
        flat, full = for_disk(metrics)
        write_json_atomic(self.out / CHANNELS_FILE, full)
        write_json_atomic(self.out / "metrics.json", flat)   # last: marks the run complete
