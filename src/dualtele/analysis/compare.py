"""`dualtele compare`: the control schemes on one experiment, side by side (docs/schemes.md).

Each scheme runs the same config (only `scheme` changes) in the lock-step runner, one
process per scheme over the cores: its scenario (a full run folder `<out>/<scheme>/`: time
series, metrics.json, figures) and its free-response stability verdict
(analysis/freeresponse.py). The comparison is written as `compare.json`, `compare.md` (the
table: within limits and the free-response verdict, the NRMSE of the six objectives, peak
forces, energies) and one figure per objective with every scheme overlaid
(`<objective>.png`, io/compare_figures.py).
"""

from __future__ import annotations

import copy
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from dualtele.analysis.energy import channel_balance, dissipated, work
from dualtele.analysis.freeresponse import FreeResponse
from dualtele.analysis.spawn import one_thread_children
from dualtele.config import base_dir_of, build_config, to_plain
from dualtele.io.metrics import OBJECTIVES
from dualtele.io.rundir import OutputError, check_writable, write_json_atomic
from dualtele.runtime.lockstep import run as run_lockstep
from dualtele.schemes import registry
from dualtele.topology import symbol

MAX_SERIES_POINTS = 4000            # samples per overlaid series kept for the figures


class CompareError(ValueError):
    """A bad --schemes list or an unusable output folder (exit status 2)."""


def parse_schemes(text: str) -> tuple[str, ...]:
    """The schemes of a comma-separated list (names, modules, or .py files relative to the
    current folder) -> their references (schemes/registry.py `resolve`)."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise CompareError("--schemes: no scheme given")
    refs = []
    for n in names:
        try:
            refs.append(registry.resolve(n, Path.cwd()))
        except registry.SchemeError as e:
            raise CompareError(f"--schemes: {e}") from None
    shown = [registry.get(r).name for r in refs]
    if len(set(shown)) != len(shown):
        raise CompareError("--schemes: a scheme is listed twice")
    return tuple(refs)


@dataclass(frozen=True)
class SchemeTask:
    """One scheme's runs (picklable: plain data only)."""
    base: dict
    scheme: str
    source: str
    base_dir: Any
    out: Path
    overwrite: bool
    free_response: bool
    loads: tuple = ()             # schemes whose blocks `base` holds (its own, the compared ones)

    def config(self):
        for ref in self.loads:    # a spawned worker knows only the shipped schemes' blocks
            registry.resolve(ref, self.base_dir)
        data = copy.deepcopy(self.base)
        data["scheme"] = self.scheme
        cfg = build_config(data, f"{self.source} [scheme={self.scheme}]", self.base_dir)
        cfg._base_dir = self.base_dir
        return cfg


def _thin(t: np.ndarray) -> slice:
    return slice(None, None, max(1, int(np.ceil(len(t) / MAX_SERIES_POINTS))))


def _peak(data: dict, node: str, sig: str) -> float:
    c = data[node]
    return float(np.max(np.hypot(c[f"{sig}_x"], c[f"{sig}_y"]))) if len(c["t"]) else 0.0


def run_scheme(task: SchemeTask) -> dict:
    """Run one scheme (scenario, then its free response): its comparison entry."""

    t0 = time.perf_counter()
    cfg = task.config()
    name = registry.get(cfg.scheme).name
    res = run_lockstep(cfg, out_dir=task.out / name, overwrite=task.overwrite)
    m, data = res.metrics, res.data
    entry: dict[str, Any] = {
        "scheme": name, "within_limits": bool(m["within_limits"]), "diverged": m.get("diverged"),
        "nrmse": {k: v["nrmse"] for k, v in m["objectives"].items()},
        "rms": {k: v["rms"] for k, v in m["objectives"].items()},
        "peak_force_N": {symbol(n, f): _peak(data, n, f) for n, f in (("m1", "F_h"), ("m2", "F_h"), ("slave", "F_e"))},
        "energy_J": work(data),
        "run": str(task.out / name),
    }
    bal = channel_balance(data, name)
    if bal:
        entry["channel_balance_min_J"] = {ch: float(b.min()) for ch, b in bal.items()}
        entry["channel_balance_final_J"] = {ch: float(b[-1]) for ch, b in bal.items()}
    if name == "tdpa":
        entry["dissipated_J"] = dissipated(data, name)
    series = {}
    for objective, (node, act, des) in OBJECTIVES.items():
        c = data[node]
        k = _thin(c["t"])
        series[objective] = {"t": c["t"][k], **{f"{w}_{a}": c[f"{col}_{a}"][k] for w, col in (("actual", act), ("desired", des))
                                          for a in ("x", "y")}}
    entry["series"] = series
    if task.free_response:
        fr = FreeResponse(cfg)
        while (nxt := fr.next_config()) is not None:
            fr.feed(run_lockstep(nxt, out_dir=None, progress=False))
        v = fr.result
        entry["free_response"] = {"verdict": v["verdict"], "growth_rate": v["growth_rate"],
                                  "growth_lo": v["growth_lo"], "growth_hi": v["growth_hi"], "reason": v.get("reason"),
                                  **({"note": v["note"]} if "note" in v else {})}
    entry["wall_s"] = round(time.perf_counter() - t0, 3)
    return entry


def compare(cfg, source: str, schemes: tuple[str, ...], out: Path, workers: int | None = None,
            overwrite: bool = False, progress: bool = True, free_response: bool = True) -> dict:
    """Run `schemes` on `cfg` in parallel and write the comparison into `out`: the summary."""
    from dualtele.io.compare_figures import objective_figures, table_markdown

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if (out / "compare.json").exists() and not overwrite:
        raise OutputError(f"{out}: already holds a comparison; choose another folder or pass --overwrite")
    check_writable(out)
    base = to_plain(cfg)
    loads = tuple(dict.fromkeys((cfg.scheme, *schemes)))
    tasks = [SchemeTask(base, s, source, base_dir_of(cfg), out, overwrite, free_response, loads) for s in schemes]
    for t in tasks:
        t.config()                               # every scheme's config validates before anything runs
    n = min(len(tasks), max(1, workers or os.cpu_count() or 1))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), unit="scheme", desc=f"compare {cfg.name}", mininterval=0.2)
    t0 = time.perf_counter()
    entries: dict[str, dict] = {}
    ex = ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn"))
    try:
        with one_thread_children():              # (every worker is spawned by these submits)
            pending = {ex.submit(run_scheme, t): t for t in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fu in done:
                t = pending.pop(fu)
                try:
                    entries[t.scheme] = fu.result()
                except OutputError:
                    raise
                except Exception as e:           # one scheme failing leaves the others' results
                    entries[t.scheme] = {"scheme": registry.get(t.scheme).name, "error": f"{type(e).__name__}: {e}"}
                if bar is not None:
                    bar.set_postfix_str(registry.get(t.scheme).name)
                    bar.update(1)
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        ex.shutdown(wait=True)
        if bar is not None:
            bar.close()
    ordered = [entries[s] for s in schemes]
    figures = objective_figures(ordered, out, f"{cfg.name}: alpha = {cfg.alpha}, d = ({cfg.delays.d1}, "
                                f"{cfg.delays.d2}, {cfg.delays.d3}) s")
    table = table_markdown(ordered)
    names = [e["scheme"] for e in ordered]
    (out / "compare.md").write_text(f"# {cfg.name}: {', '.join(names)}\n\n{table}\n")
    summary = {"config": source, "config_hash": cfg.hash(), "schemes": names, "workers": n,
               "wall_s": round(time.perf_counter() - t0, 3), "table": str(out / "compare.md"),
               "figures": [str(p) for p in figures],
               "results": {e["scheme"]: {k: v for k, v in e.items() if k != "series"} for e in ordered}}
    write_json_atomic(out / "compare.json", summary)
    summary["table_markdown"] = table
    return summary
