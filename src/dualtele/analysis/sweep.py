"""Parameter sweeps: every grid point's verdict, objectives and (optionally) analyses, in a CSV.

* The grid comes from ``--vary`` axes (:mod:`dualtele.analysis.grid`).
* Each point runs its scenario (objectives, ``within_limits``) and its free response (the
  ``verdict``: stable, unstable or undecided, with the growth rate and its 95 % interval), see
  :mod:`dualtele.analysis.points` and :mod:`dualtele.analysis.freeresponse`.
* Points run on a backend (:mod:`dualtele.analysis.backends`): the batched lock-step runner by
  default (a local process pool for what it does not cover), the process pool alone, or a
  Dask cluster. Each finished point is appended to the CSV and flushed, so an
  interrupted sweep resumes by skipping the points whose parameter values are already there,
  once ``sweep.json`` shows the rows come from the same base configuration, varied keys and
  ``--analytic`` (:mod:`dualtele.analysis.sweepid`); otherwise it refuses, or with
  ``overwrite`` starts afresh.
* ``map.png`` (:mod:`dualtele.analysis.maps`) and ``sweep.json`` summarise it.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

from dualtele.analysis.backends import make_backend
from dualtele.analysis.grid import Axis, SweepError, grid, parse_cell, point_key
from dualtele.analysis.maps import plot_map
from dualtele.analysis.points import ANALYTIC_COLUMNS, SIM_COLUMNS, PointTask
from dualtele.analysis.sweepid import check_resume, identity, recorded
from dualtele.io.rundir import write_json_atomic

STABILITY_VERDICTS = ("stable", "unstable", "undecided")
TEXT_COLUMNS = {"verdict", "fr_reason", "diverged", "an_dominant"}


class Sweep:
    """A sweep over ``axes`` from a base config dict, writing ``out/sweep.csv`` and ``out/map.png``."""

    def __init__(self, base: dict, axes: list[Axis], out: Path, source: str = "<config>", base_dir=None,
                 analytic: bool = False, overrides: tuple[str, ...] = ()):
        if not axes:
            raise SweepError("give at least one --vary KEY=SPEC")
        self.base, self.axes, self.out = base, axes, Path(out)
        self.source, self.base_dir, self.analytic = source, base_dir, analytic
        self.points = grid(axes)
        self.columns = [a.label for a in axes] + SIM_COLUMNS + (ANALYTIC_COLUMNS if analytic else [])
        self.csv_path = self.out / "sweep.csv"
        self.identity = identity(base, axes, source, tuple(overrides), analytic)

    def task(self, values) -> PointTask:
        return PointTask(self.base, tuple(self.axes), tuple(values), self.source, self.base_dir, self.analytic)

    def validate_points(self) -> None:
        """Build every point's config before anything runs: a bad value fails fast (ConfigError)."""
        from dualtele.runtime.lockstep import check_lockstep
        for v in self.points:
            check_lockstep(self.task(v).config())        # a live operator cannot be swept

    def repair(self) -> None:
        """Drop a last line cut short by an interruption (no trailing newline), so appends stay aligned."""
        if not self.csv_path.exists():
            return
        data = self.csv_path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(self.csv_path, "r+b") as f:
                f.truncate(cut)

    def has_rows(self) -> bool:
        if not self.csv_path.exists():
            return False
        with open(self.csv_path, newline="") as f:
            r = csv.reader(f)
            return next(r, None) is not None and next(r, None) is not None

    def check_resume(self) -> None:
        """Refuse (SweepError) when the folder's rows come from another base, varied keys or --analytic."""
        if self.has_rows():
            check_resume(self.out, recorded(self.out), self.identity)

    def start_afresh(self) -> None:
        """Remove the folder's sweep (call once every point has validated)."""
        for name in ("sweep.csv", "sweep.json", "map.png"):
            try:
                (self.out / name).unlink(missing_ok=True)
            except OSError as e:
                raise SweepError(f"{self.out / name}: cannot remove it to start afresh: {e}") from None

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

    def run(self, workers: int | None = None, progress: bool = True, backend=None, overwrite: bool = False) -> dict:
        """Run the points not yet in the CSV on ``backend`` (default: the batched runner, with the
        local process pool for the points it does not cover); ``overwrite``: drop the folder's
        sweep first, else refuse one made from another base (SweepError)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"{self.out}: cannot create the sweep folder: {e}") from None
        if overwrite:
            self.start_afresh()
        self.repair()
        self.check_resume()
        done = self.done_keys()
        self._write_json({"base": self.identity})        # before the first row: what the rows come from
        todo = [v for v in self.points if point_key(v) not in done]
        backend = backend if backend is not None else make_backend(None, workers)
        t0 = time.perf_counter()
        new_file = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
        failures: list[str] = []
        ran_on: set[str] = set()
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
                    # a point the batch did not run ran on the backend's pool (the batch's own: processes)
                    row["backend"] = row.get("backend") or ("processes" if backend.name == "batch" else backend.name)
                    ran_on.add(row["backend"])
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
        plot_map(rows, self.axes, fig, title=Path(self.source).name)
        summary = {
            "csv": str(self.csv_path), "figure": str(fig), "points": len(self.points),
            "ran": len(todo), "skipped_already_done": len(self.points) - len(todo),
            "backend": ", ".join(sorted(ran_on)) or backend.name, "workers": backend.workers, "wall_s": round(time.perf_counter() - t0, 3),
            **{v: sum(1 for r in rows if r["verdict"] == v) for v in STABILITY_VERDICTS},
            "axes": {a.label: list(a.values) for a in self.axes},
            "failed": len(failures), "failures": failures[:10],
            "base": self.identity,
        }
        if self.analytic:
            decided = [r for r in rows if r["verdict"] in ("stable", "unstable")]
            for col, name in (("sa_stable", "sampled"), ("an_stable", "continuous")):
                both = [r for r in decided if isinstance(r.get(col), bool)]
                summary[f"{name}_agrees_with_free_response"] = sum(
                    1 for r in both if r[col] == (r["verdict"] == "stable"))
                summary[f"{name}_compared"] = len(both)
        self._write_json(summary)
        return summary

    def _write_json(self, data: dict) -> None:
        try:
            write_json_atomic(self.out / "sweep.json", data)
        except OSError as e:
            raise SweepError(f"{self.out / 'sweep.json'}: cannot write it: {e}") from None


def read_rows(path: Path, columns: list[str]) -> list[dict]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        rows = []
        for row in r:
            if None in row or any(row.get(c) is None for c in columns):
                continue            # a line cut short by an interruption
            rows.append({k: None if v == "" else (v if k in TEXT_COLUMNS else parse_cell(v)) for k, v in row.items()})
    return rows
