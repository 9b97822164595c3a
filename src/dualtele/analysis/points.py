"""One sweep point: its config, the runs it needs, and its CSV row.

A point needs two kinds of lock-step run: the *scenario* (the config as written, operators
and all), which gives the objectives (NRMSE/RMS of the six errors, eqs. 4-9) and whether the
run stayed within the limits; and the *free response*
(:mod:`dualtele.analysis.freeresponse`), which gives the stability verdict. With ``analytic``
the continuous analysis, the sampled-data analysis and the passivity test are added.

:class:`PointJob` exposes the runs as configs to be run and results to be fed back, so that a
backend which steps many runs together (a batched runner) can drive many points at once;
:func:`evaluate` drives one point with the lock-step runner (what the process-pool and the
distributed backends call in their workers).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from dualtele.analysis.freeresponse import FreeResponse
from dualtele.analysis.grid import Axis, format_value
from dualtele.analysis.models import linear_model
from dualtele.config import build_config, set_dotted
from dualtele.io.metrics import OBJECTIVES
from dualtele.runtime.lockstep import run as run_lockstep

OBJ_NAMES = tuple(OBJECTIVES)           # x_s, x_m1, x_m2, F_h1, F_h2, F_e (the paper's symbols)
SIM_COLUMNS = (["verdict", "growth_rate", "growth_lo", "growth_hi", "fr_duration", "fr_reason",
                "within_limits", "diverged"]
               + [f"nrmse_{o}" for o in OBJ_NAMES] + [f"rms_{o}" for o in OBJ_NAMES] + ["max_abs_S", "backend", "wall_s"])
# the analyses' rates are growth rates like the free response's (< 0 decays): minus their margins
ANALYTIC_COLUMNS = ["an_stable", "an_growth_rate", "an_dominant", "sa_stable", "sa_growth_rate", "sa_freq_hz", "sa_states",
                    "pass_min_eig", "pass_w_at_min"]


@dataclass(frozen=True)
class PointTask:
    """Everything a worker needs to evaluate a point (picklable: plain data only)."""
    base: dict
    axes: tuple[Axis, ...]
    values: tuple
    source: str
    base_dir: Any
    analytic: bool

    def config(self):
        data = dict(self.base)
        for a, v in zip(self.axes, self.values):
            for k in a.keys:
                _own_path(data, k)
                set_dotted(data, k, v)
        where = ", ".join(f"{a.label}={format_value(v)}" for a, v in zip(self.axes, self.values))
        cfg = build_config(data, f"{self.source} [{where}]", self.base_dir)
        cfg._base_dir = self.base_dir
        return cfg


def _own_path(data: dict, key: str) -> None:
    """Copy the blocks on the dotted `key`'s path in `data` (a shallow copy of the sweep's base),
    so that setting the key leaves the base as it is; the rest stays shared (validation reads
    it, nothing writes it)."""
    node = data
    for p in key.split(".")[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            return
        node[p] = node = dict(nxt)


class PointJob:
    """The runs of one point: ``pending()`` lists (tag, config) still to run, ``feed(tag, result)``
    takes a finished run, ``row()`` gives the CSV row once nothing is pending."""

    def __init__(self, task: PointTask):
        self.task = task
        self.cfg = task.config()
        self.t0 = time.perf_counter()
        self.scenario = None
        self.fr = FreeResponse(self.cfg)

    def pending(self) -> list[tuple[str, Any]]:
        out = []
        if self.scenario is None:
            out.append(("scenario", self.cfg))
        nxt = self.fr.next_config()
        if nxt is not None:
            out.append(("free", nxt))
        return out

    def feed(self, tag: str, res) -> None:
        if tag == "scenario":
            self.scenario = res
        else:
            self.fr.feed(res)

    def row(self, analytic: dict | None = None) -> dict:
        """The CSV row; `analytic`: the point's analysis columns if computed elsewhere
        (:func:`analytic_point`), else they are computed here."""
        if self.pending():
            raise RuntimeError("the point still has runs pending")
        task, m, v = self.task, self.scenario.metrics, self.fr.result
        row: dict[str, Any] = {a.label: format_value(x) for a, x in zip(task.axes, task.values)}
        row.update(verdict=v["verdict"], growth_rate=v["growth_rate"], growth_lo=v["growth_lo"],
                   growth_hi=v["growth_hi"], fr_duration=v["duration_s"], fr_reason=v.get("reason", ""),
                   within_limits=bool(m["within_limits"]), diverged=m.get("diverged") or "")
        for o in OBJ_NAMES:
            ob = m["objectives"].get(o, {})
            row[f"nrmse_{o}"] = ob.get("nrmse")
            row[f"rms_{o}"] = ob.get("rms")
        row["max_abs_S"] = m.get("sliding", {}).get("max_abs_S")
        if task.analytic:
            row.update(analytic if analytic is not None else analytic_columns(self.cfg))
        row["backend"] = "batch" if m.get("runner", {}).get("kind") == "batch" else None   # else: the sweep's pool
        row["wall_s"] = round(time.perf_counter() - self.t0, 3)
        return row


def analytic_columns(cfg) -> dict:
    model = linear_model(cfg.scheme)
    if model is None:               # the analyses model the paper's law: a baseline scheme's point has none
        return dict.fromkeys(ANALYTIC_COLUMNS)
    from dualtele.analysis import passivity, stability
    from dualtele.analysis.sampled_spectrum import analyse_sampled
    p = model.parameters(cfg)
    st = stability.analyse(p)
    sa = analyse_sampled(cfg, n_modes=2)
    pa = passivity.analyse(p)
    return {"an_stable": st.stable, "an_growth_rate": _neg(st.margin), "an_dominant": st.dominant,
            "sa_stable": sa.stable, "sa_growth_rate": _neg(sa.margin), "sa_freq_hz": sa.modes[0].freq_hz if sa.modes else None,
            "sa_states": sa.states, "pass_min_eig": pa.min_eig, "pass_w_at_min": pa.w_at_min}


def _neg(v):
    return None if v is None else -v


def analytic_point(task: PointTask) -> dict:
    """The analysis columns of a point (for a worker process, beside a batched runner)."""
    return analytic_columns(task.config())


def evaluate(task: PointTask) -> dict:
    """One point, run by run with the lock-step runner (nothing written): its CSV row."""
    job = PointJob(task)
    while todo := job.pending():
        for tag, cfg in todo:
            job.feed(tag, run_lockstep(cfg, out_dir=None, progress=False))
    return job.row()
