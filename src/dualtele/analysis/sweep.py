"""Parameter sweeps: the lock-step simulation (and optionally the analytic checks) over a grid.

* ``--vary KEY=SPEC``: KEY is a dotted config key (``env.K_e``) or a shorthand (``d1``, ``d2``,
  ``d3`` for ``delays.d1`` ...); SPEC is ``start:stop:step`` (stop included within float
  tolerance) or a list ``a,b,c`` (one value is a list of one).
* ``stable`` in the CSV is the simulation's verdict: within the configured limits *and* no
  growing oscillation envelope (see :func:`dualtele.analysis.stability.sim_verdict`);
  ``within_limits`` is the runner's own flag alone.
* Points run in parallel in a ``spawn`` process pool, one process per core; each finished
  point is appended to the CSV and flushed, so an interrupted sweep resumes by skipping the
  points whose parameter values are already in the CSV.
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import yaml

SHORTHANDS = {"d1": "delays.d1", "d2": "delays.d2", "d3": "delays.d3"}
OBJ_NAMES = ("x_s", "x_m1", "x_m2", "F_h1", "F_h2", "F_e")
SIM_COLUMNS = (["stable", "within_limits", "growth_rate", "diverged"] + [f"nrmse_{o}" for o in OBJ_NAMES] + [f"rms_{o}" for o in OBJ_NAMES]
               + ["max_abs_S", "wall_s"])
ANALYTIC_COLUMNS = ["an_stable", "an_margin", "an_dominant", "pass_min_eig", "pass_w_at_min"]


class SweepError(ValueError):
    """A bad --vary specification or an unusable output folder (exit status 2)."""


@dataclass(frozen=True)
class Axis:
    key: str          # full dotted key
    label: str        # as the user wrote it
    values: tuple


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise SweepError(f"--vary {what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise SweepError(f"--vary {what}: {text!r} is not finite")
    return v


def _clean(v: float) -> float | int:
    """Round away float noise of ``start + i*step`` (12 significant digits)."""
    r = float(f"{v:.12g}")
    return int(r) if r.is_integer() and abs(r) < 2**53 else r


def parse_vary(item: str) -> Axis:
    """``KEY=start:stop:step`` or ``KEY=a,b,c`` -> Axis."""
    if "=" not in item:
        raise SweepError(f"--vary {item!r}: expected KEY=start:stop:step or KEY=a,b,c")
    label, spec = (x.strip() for x in item.split("=", 1))
    if not label:
        raise SweepError(f"--vary {item!r}: empty key")
    if not spec:
        raise SweepError(f"--vary {item!r}: no values")
    key = SHORTHANDS.get(label, label)
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepError(f"--vary {item!r}: a range is start:stop:step")
        a, b, st = (_number(x, item) for x in parts)
        if st <= 0:
            raise SweepError(f"--vary {item!r}: step must be > 0")
        if b < a:
            raise SweepError(f"--vary {item!r}: stop must be >= start")
        n = int(math.floor((b - a) / st * (1 + 1e-12) + 1e-9)) + 1
        if n > 100_000:
            raise SweepError(f"--vary {item!r}: {n} values is too many")
        values = tuple(_clean(a + i * st) for i in range(n))
    else:
        vals = []
        for tok in spec.split(","):
            tok = tok.strip()
            if not tok:
                raise SweepError(f"--vary {item!r}: empty list element")
            try:
                v = yaml.safe_load(tok)
            except yaml.YAMLError:
                v = tok
            vals.append(_clean(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
        values = tuple(vals)
    if len(set(map(repr, values))) != len(values):
        raise SweepError(f"--vary {item!r}: repeated values")
    return Axis(key, label, values)


def grid(axes: list[Axis]) -> list[tuple]:
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise SweepError("--vary: the same key is varied twice")
    return list(itertools.product(*(a.values for a in axes)))


def point_key(values) -> tuple[str, ...]:
    """The identity of a point in the CSV: its parameter values as text."""
    return tuple(_fmt_value(v) for v in values)


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return repr(_clean(v))
    return str(v)


def _parse_cell(text: str):
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return _clean(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


def point_config(base: dict, axes: list[Axis], values, source: str, base_dir):
    from dualtele.config import build_config, set_dotted
    data = copy.deepcopy(base)
    for a, v in zip(axes, values):
        set_dotted(data, a.key, v)
    where = ", ".join(f"{a.label}={_fmt_value(v)}" for a, v in zip(axes, values))
    return build_config(data, f"{source} [{where}]", base_dir)


def run_point(base: dict, axes: list[Axis], values, source: str, base_dir, analytic: bool) -> dict:
    """One grid point (runs in a worker process): simulate, optionally analyse; a CSV row."""
    from dualtele.analysis.stability import sim_verdict
    from dualtele.runtime.lockstep import run
    cfg = point_config(base, axes, values, source, base_dir)
    t0 = time.perf_counter()
    res = run(cfg, out_dir=None, progress=False)
    m = res.metrics
    verdict = sim_verdict(cfg, res)
    row: dict[str, Any] = {a.label: _fmt_value(v) for a, v in zip(axes, values)}
    row["stable"] = verdict["stable"]
    row["within_limits"] = verdict["within_limits"]
    row["growth_rate"] = verdict["growth_rate_per_s"]
    row["diverged"] = m.get("diverged") or ""
    for o in OBJ_NAMES:
        ob = m["objectives"].get(o, {})
        row[f"nrmse_{o}"] = ob.get("nrmse")
        row[f"rms_{o}"] = ob.get("rms")
    row["max_abs_S"] = m.get("sliding", {}).get("max_abs_S")
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    if analytic:
        from dualtele.analysis import passivity, stability
        from dualtele.analysis.hybrid import params_from_config
        p = params_from_config(cfg)
        st = stability.analyse(p)
        pa = passivity.analyse(p)
        row.update(an_stable=st.stable, an_margin=st.margin, an_dominant=st.dominant,
                   pass_min_eig=pa.min_eig, pass_w_at_min=pa.w_at_min)
    return row


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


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

    def validate_points(self) -> None:
        """Build every point's config before anything runs: a bad value fails fast (ConfigError)."""
        for v in self.points:
            point_config(self.base, self.axes, v, self.source, self.base_dir)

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
            return {point_key(_parse_cell(c) for c in row[:n]) for row in r if len(row) == len(self.columns)}

    def run(self, workers: int | None = None, progress: bool = True) -> dict:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"{self.out}: cannot create the sweep folder: {e}") from None
        self.repair()
        done = self.done_keys()
        todo = [v for v in self.points if point_key(v) not in done]
        workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
        t0 = time.perf_counter()
        new_file = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
        interrupted = False
        failures: list[str] = []
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(self.points), initial=len(self.points) - len(todo), unit="pt",
                       desc="sweep", smoothing=0.1)
        with open(self.csv_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            if new_file:
                w.writeheader()
                f.flush()
            if todo:
                ex = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                         initializer=_init_worker)
                try:
                    pending = {ex.submit(run_point, self.base, self.axes, v, self.source, self.base_dir,
                                         self.analytic) for v in todo}
                    while pending:
                        fin, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for fu in fin:
                            try:
                                row = fu.result()
                            except Exception as e:      # a point that crashed is not "done": retried on resume
                                failures.append(f"{type(e).__name__}: {e}")
                                continue
                            w.writerow(row)
                            f.flush()
                            os.fsync(f.fileno())
                            if bar is not None:
                                bar.update(1)
                except KeyboardInterrupt:
                    interrupted = True
                    ex.shutdown(wait=False, cancel_futures=True)
                    raise
                finally:
                    if not interrupted:
                        ex.shutdown(wait=True)
                    if bar is not None:
                        bar.close()
            elif bar is not None:
                bar.close()
        rows = read_rows(self.csv_path, self.columns)
        fig = self.out / "map.png"
        plot_map(rows, self.axes, fig)
        summary = {
            "csv": str(self.csv_path), "figure": str(fig), "points": len(self.points),
            "ran": len(todo), "skipped_already_done": len(self.points) - len(todo),
            "workers": workers, "wall_s": round(time.perf_counter() - t0, 3),
            "stable": sum(1 for r in rows if r["stable"] is True),
            "unstable": sum(1 for r in rows if r["stable"] is False),
            "axes": {a.label: list(a.values) for a in self.axes},
            "failed": len(failures), "failures": failures[:10],
        }
        if self.analytic:
            both = [r for r in rows if isinstance(r.get("an_stable"), bool)]
            summary["analytic_agrees_with_sim"] = sum(1 for r in both if r["an_stable"] == r["stable"])
            summary["analytic_compared"] = len(both)
        (self.out / "sweep.json").write_text(json.dumps(summary, indent=1))
        return summary


def read_rows(path: Path, columns: list[str]) -> list[dict]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        rows = []
        for row in r:
            if None in row or any(row.get(c) is None for c in columns):
                continue            # a line cut short by an interruption
            rows.append({k: _parse_cell(v) if v != "" else None for k, v in row.items()})
    return rows


def plot_map(rows: list[dict], axes: list[Axis], path: Path) -> None:
    """Stable/unstable and the slave-position NRMSE over the first one or two varied keys
    (one panel per combination of the other keys, up to 12)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    def num(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    xa = axes[0]
    ya = axes[1] if len(axes) > 1 else None
    rest = axes[2:]
    combos = list(itertools.product(*(a.values for a in rest)))[:12] or [()]
    ncol = min(3, len(combos))
    nrow = math.ceil(len(combos) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(5 * ncol, 4 * nrow), squeeze=False)
    errs = [r["nrmse_x_s"] for r in rows if num(r.get("nrmse_x_s")) and r["nrmse_x_s"] > 0]
    norm = matplotlib.colors.LogNorm(vmin=min(errs), vmax=max(max(errs), min(errs) * 1.0001)) if errs else None
    sc = None
    for k, combo in enumerate(combos):
        ax = axs[k // ncol][k % ncol]
        sel = [r for r in rows if all(point_key([r[a.label]]) == point_key([v]) for a, v in zip(rest, combo))]
        xcat = not all(num(v) for v in xa.values)
        xpos = {point_key([v]): i for i, v in enumerate(xa.values)}

        def X(r):
            return xpos.get(point_key([r[xa.label]]), np.nan) if xcat else r[xa.label]
        if ya is None:
            st = [r for r in sel if r["stable"] is True]
            un = [r for r in sel if r["stable"] is not True]
            ax.plot([X(r) for r in st], [r["nrmse_x_s"] if num(r["nrmse_x_s"]) else np.nan for r in st], "o",
                    color="C0", label="stable")
            for r in un:
                ax.axvline(X(r), color="C3", alpha=0.3)
            ax.plot([], [], color="C3", alpha=0.5, label="unstable")
            ax.set_yscale("log")
            ax.set_ylabel("NRMSE of x_s")
            ax.legend(fontsize=8)
        else:
            ycat = not all(num(v) for v in ya.values)
            ypos = {point_key([v]): i for i, v in enumerate(ya.values)}

            def Y(r):
                return ypos.get(point_key([r[ya.label]]), np.nan) if ycat else r[ya.label]
            st = [r for r in sel if r["stable"] is True and num(r["nrmse_x_s"]) and r["nrmse_x_s"] > 0]
            if st:
                sc = ax.scatter([X(r) for r in st], [Y(r) for r in st], c=[r["nrmse_x_s"] for r in st], norm=norm,
                                cmap="viridis", s=60, marker="s")
            un = [r for r in sel if r["stable"] is not True]
            ax.scatter([X(r) for r in un], [Y(r) for r in un], marker="x", color="C3", s=50, label="unstable")
            ax.set_ylabel(ya.label)
            if ycat:
                ax.set_yticks(range(len(ya.values)), [str(v) for v in ya.values])
            elif all(v > 0 for v in ya.values) and max(ya.values) / min(ya.values) > 20:
                ax.set_yscale("log")
            if un:
                ax.legend(fontsize=8, loc="best")
        if xcat:
            ax.set_xticks(range(len(xa.values)), [str(v) for v in xa.values])
        ax.set_xlabel(xa.label)
        ax.set_title(", ".join(f"{a.label}={v}" for a, v in zip(rest, combo)) or "sweep", fontsize=9)
        ax.grid(True, alpha=0.3)
    for k in range(len(combos), nrow * ncol):
        axs[k // ncol][k % ncol].axis("off")
    if sc is not None:
        fig.colorbar(sc, ax=axs.ravel().tolist(), label="NRMSE of x_s (stable points)")
    fig.suptitle("sweep: x = unstable in simulation; colour = slave position error")
    fig.savefig(path, dpi=110)
    plt.close(fig)
