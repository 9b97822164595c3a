"""Parameter sweeps: every grid point's verdict, objectives and (optionally) analyses, in a CSV.

* The grid comes from ``--vary`` axes (:mod:`dualtele.analysis.grid`).
* Each point runs its scenario (objectives, ``within_limits``) and its free response (the
  ``verdict``: stable, unstable or undecided, with the growth rate and its 95 % interval), see
  :mod:`dualtele.analysis.points` and :mod:`dualtele.analysis.freeresponse`.
* Points run on a backend (:mod:`dualtele.analysis.backends`): the batched lock-step runner by
  default (a local process pool for what it does not cover), the process pool alone, or a
  Dask cluster. Each finished point is appended to the CSV and flushed, so an
  interrupted sweep resumes by skipping the points whose parameter values are already there.
* ``map.png`` (:mod:`dualtele.analysis.maps`) and ``sweep.json`` summarise it.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

from dualtele.analysis.grid import Axis, SweepError, grid, parse_cell, point_key
from dualtele.analysis.points import ANALYTIC_COLUMNS, SIM_COLUMNS, PointTask

VERDICTS = ("stable", "unstable", "undecided")
TEXT_COLUMNS = {"verdict", "fr_reason", "diverged", "an_dominant"}


class Sweep:
    """A sweep over ``axes`` from a base config dict, writing ``out/sweep.csv`` and ``out/map.png``."""

    def __init__(self, base: dict, axes: list[Axis], out: Path, source: str = "<config>", base_dir=None,
                 analytic: bool = False):
        if not axes:
            raise SweepError("give at least one --vary KEY=SPEC")
        self.base, self.axes, self.out = base, axes, Path(out)
        self.source, self.base_dir, self.analytic = source, base_dir, analytic
        self.points = grid(axes)
        self.columns = [a.label for a in axes] + SIM_COLUMNS + (ANALYTIC_COLUMNS if analytic else [])
        self.csv_path = self.out / "sweep.csv"

    def task(self, values) -> PointTask:
        return PointTask(self.base, tuple(self.axes), tuple(values), self.source, self.base_dir, self.analytic)

    def validate_points(self) -> None:
        """Build every point's config before anything runs: a bad value fails fast (ConfigError)."""
        for v in self.points:
            self.task(v).config()

    def repair(self) -> None:
        """Drop a last line cut short by an interruption (no trailing newline), so appends stay aligned."""
        if not self.csv_path.exists():
            return
        data = self.csv_path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(self.csv_path, "r+b") as f:
                f.truncate(cut)

    def done_keys(self) -> set[tuple[str, ...]]:
        if not self.csv_path.exists():
            return set()
        with open(self.csv_path, newline="") as f:
            r = csv.reader(f)
            header = next(r, None)
            if header is None:
                return set()
            if header != self.columns:
                raise SweepError(f"{self.csv_path}: holds a sweep with other columns ({', '.join(header[:6])}...); "
                                 "resume only with the same --vary keys and --analytic choice, or use another --out")
            n = len(self.axes)
            return {point_key(parse_cell(c) for c in row[:n]) for row in r if len(row) == len(self.columns)}

    def run(self, workers: int | None = None, progress: bool = True, backend=None) -> dict:
        """Run the points not yet in the CSV on ``backend`` (default: the batched runner, with the
        local process pool for the points it does not cover)."""
        from dualtele.analysis.backends import make_backend
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"{self.out}: cannot create the sweep folder: {e}") from None
        self.repair()
        done = self.done_keys()
        todo = [v for v in self.points if point_key(v) not in done]
        backend = backend if backend is not None else make_backend(None, workers)
        t0 = time.perf_counter()
        new_file = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
        failures: list[str] = []
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(self.points), initial=len(self.points) - len(todo), unit="pt",
                       desc="sweep", smoothing=0.1)
        cancel = False
        try:
            with open(self.csv_path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.columns)
                if new_file:
                    w.writeheader()
                    f.flush()
                for task, row in backend.run([self.task(v) for v in todo]):
                    if isinstance(row, BaseException):
                        where = ", ".join(f"{a.label}={v}" for a, v in zip(self.axes, task.values))
                        failures.append(f"[{where}] {type(row).__name__}: {row}")
                        continue
                    w.writerow(row)
                    f.flush()
                    os.fsync(f.fileno())
                    if bar is not None:
                        bar.update(1)
        except KeyboardInterrupt:
            cancel = True
            raise
        finally:
            backend.close(cancel=cancel)
            if bar is not None:
                bar.close()
        rows = read_rows(self.csv_path, self.columns)
        fig = self.out / "map.png"
        from dualtele.analysis.maps import plot_map
        plot_map(rows, self.axes, fig, title=Path(self.source).name)
        summary = {
            "csv": str(self.csv_path), "figure": str(fig), "points": len(self.points),
            "ran": len(todo), "skipped_already_done": len(self.points) - len(todo),
            "backend": backend.name, "workers": backend.workers, "wall_s": round(time.perf_counter() - t0, 3),
            **{v: sum(1 for r in rows if r["verdict"] == v) for v in VERDICTS},
            "axes": {a.label: list(a.values) for a in self.axes},
            "failed": len(failures), "failures": failures[:10],
        }
        if self.analytic:
            decided = [r for r in rows if r["verdict"] in ("stable", "unstable")]
            for col, name in (("sa_stable", "sampled"), ("an_stable", "continuous")):
                both = [r for r in decided if isinstance(r.get(col), bool)]
                summary[f"{name}_agrees_with_free_response"] = sum(
                    1 for r in both if r[col] == (r["verdict"] == "stable"))
                summary[f"{name}_compared"] = len(both)
        (self.out / "sweep.json").write_text(json.dumps(summary, indent=1))
        return summary


def read_rows(path: Path, columns: list[str]) -> list[dict]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        rows = []
        for row in r:
            if None in row or any(row.get(c) is None for c in columns):
                continue            # a line cut short by an interruption
            rows.append({k: None if v == "" else (v if k in TEXT_COLUMNS else parse_cell(v)) for k, v in row.items()})
    return rows
