"""Merge the three node processes' outputs into the run folder's `columns.json`,
`metrics.json` (the lock-step runner's metrics plus timing statistics) and `figures/`.
The metrics are computed from the nodes' files (only the columns they need are read); on a
full disk the figures are skipped (said in `metrics.json`) and a metrics.json that cannot be
written is an OutputError naming the file."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import yaml

from dualtele.config import yaml_load
from dualtele.io.channels import channel_lines, CHANNELS_FILE, for_disk
from dualtele.io.chunkwriter import write_problem
from dualtele.io.metrics import OBJECTIVES, compute_metrics
from dualtele.io.rundir import OutputError, write_json_atomic
from dualtele.io.timeseries import Columns, read_timeseries
from dualtele.schemes import registry
from dualtele.topology import NODES


def _read_plain_config(out: Path) -> dict:
    # the dumped effective config, read as plain data: re-validating it would resolve CSV
    # profile paths against the run folder
    p = out / "config.yaml"
    if not p.is_file():
        logs = [f"{n}.log" for n in NODES if (out / f"{n}.log").is_file()]
        if logs:       # the nodes write config.yaml at the agreed start: this run never started
            raise OutputError(f"{out}: no config.yaml: the run never started (its nodes' logs say why: {', '.join(logs)})")
        raise OutputError(f"{out}: no config.yaml: not a run folder written by the nodes")
    try:
        return yaml_load(p.read_text()) or {}
    except yaml.YAMLError as e:            # hand-edited: a duplicate key, a syntax error
        raise OutputError(f"{p}: {e}") from None


# the columns the metrics use (a long run's files are read only in part)
_SIGNALS = {"t", "saturated", "S", "x_sd", "F_h_hat", "F_e_hat"} | {c for _, a, d in OBJECTIVES.values() for c in (a, d)}
REPORT_COLUMNS = {f"{s}{sfx}" for s in _SIGNALS for sfx in ("", "_x", "_y")}


def report_columns(node: str, scheme: str) -> set[str]:
    """The columns of `node`'s CSV the report reads: the metrics' and the figures' under
    `scheme` (a baseline's figure plots its tracking error e, which the metrics never read)."""
    from dualtele.io.panels import figure_columns
    return REPORT_COLUMNS | figure_columns(scheme)[node]


def _plain_hash(cfg: dict) -> str:
    """config_hash (config/experiment.py) of the dumped config, read as plain data."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]


def report(out: Path) -> dict:
    """metrics.json and figures from the run folder's files. Every node's CSV is needed; a node
    without stats (killed, or a lock-step run that was interrupted) gives metrics over the rows
    recorded, marked `runner.complete: false` with the missing files in `runner.missing`."""
    out = Path(out)
    if not out.is_dir():
        raise OutputError(f"{out}: no such run folder")
    cfg = _read_plain_config(out)
    no_csv = [f"{n}.csv" for n in NODES if not (out / f"{n}.csv").is_file()]
    if no_csv:
        raise OutputError(f"{out}: missing node outputs: {', '.join(no_csv)}: no metrics without every node's "
                          f"time series (did all three nodes write into this folder?)")
    stats = {n: json.loads((out / f"{n}.stats.json").read_text()) for n in NODES if (out / f"{n}.stats.json").is_file()}
    missing = [f"{n}.stats.json" for n in NODES if n not in stats]
    if len({s["experiment_hash"] for s in stats.values()}) > 1:
        which = ", ".join(f"{n}: {s['experiment_hash']}" for n, s in stats.items())
        raise OutputError(f"{out}: the three nodes ran different configs ({which})")
    scheme = cfg.get("scheme", "paper")
    try:
        scheme = registry.resolve(str(scheme), out)
    except registry.SchemeError as e:
        raise OutputError(f"{out}: the run's scheme cannot be loaded here: {e}") from None
    data = {n: read_timeseries(out / f"{n}.csv", columns=report_columns(n, scheme)) for n in NODES}
    empty = [f"{n}.csv" for n in NODES if not len(data[n]["t"])]
    if empty:
        raise OutputError(f"{out}: {', '.join(empty)} holds no rows: nothing to report")
    _write(out / "columns.json", {n: stats[n]["columns"] if n in stats else Columns.of(n, scheme).schema() for n in NODES})
    diverged = next((stats[n]["diverged"] for n in stats if stats[n].get("diverged")), None)
    warmup = float(cfg.get("limits", {}).get("warmup", 1.0))
    chash = next((stats[n]["config_hash"] for n in ("slave", "m1", "m2") if n in stats), None) or _plain_hash(cfg)
    metrics = compute_metrics(data, warmup, chash, diverged)
    metrics["channels"] = {}
    for n in stats:
        metrics["channels"].update(stats[n]["channels"])
    nodes = {}
    for n, s in stats.items():
        nodes[n] = {"ticks": s["ticks"], "ticks_planned": s["ticks_planned"], "t_end_s": s["t_end_s"],
                    "exit": s.get("exit"), "stop": s.get("stop"), "start": s.get("start"),
                    "bus": s.get("bus"), "peer_events": s.get("peer_events", []), "stalls": s.get("stalls"),
                    **s["timing"]}
    if stats or any((out / f"{n}.log").is_file() for n in NODES):
        metrics["runner"] = {
            "kind": "realtime",
            "complete": not missing and diverged is None
                        and all(s["ticks"] + s.get("ticks_skipped", 0) == s["ticks_planned"] and not s.get("stop")
                                for s in stats.values()),
            "missing": missing,      # a node killed: metrics over the rows it recorded
            "nodes": nodes,
        }
    else:                            # the lock-step runner's files (it writes metrics.json only at its end)
        tm = cfg.get("timing", {})
        planned = int(round(tm.get("duration", 0) / tm.get("Ts", 1))) // int(cfg.get("output", {}).get("decimate", 1)) + 1
        rows = {n: int(len(data[n]["t"])) for n in NODES}
        metrics["runner"] = {"kind": "lockstep", "complete": all(r == planned for r in rows.values()),
                             "missing": [], "rows": rows, "rows_planned": planned, "nodes": {}}
    if any((s.get("stop") or {}).get("kind") == "peer_lost" for s in stats.values()):
        metrics["within_limits"] = False   # cut short by a node's guard (a lost peer): no verdict of a whole run
    metrics["timing"] = {
        n: {"period_error_p50_s": nodes[n]["period_error_s"].get("p50"),
            "period_error_p99_s": nodes[n]["period_error_s"].get("p99"),
            "period_error_max_s": nodes[n]["period_error_s"].get("max"),
            "deadline_misses": nodes[n]["deadline_misses"]} for n in nodes}
    if cfg.get("output", {}).get("figures", True):
        from dualtele.io.figures import write_figures
        d = cfg.get("delays", {})
        try:
            named = "" if scheme == "paper" else f" ({registry.name_of(scheme)} scheme)"
            write_figures(data, out / "figures", f"{cfg.get('name', 'experiment')}{named}: alpha = {cfg.get('alpha')}, "
                          f"d = ({d.get('d1')}, {d.get('d2')}, {d.get('d3')}) s", scheme)
            from dualtele.io.channel_figure import write_network_figure
            write_network_figure(metrics["channels"], out / "figures" / "network.png",
                                 f"{cfg.get('name', 'experiment')}: channel delays (three processes)",
                                 cfg.get("timing", {}).get("Ts"))
        except OSError as e:          # e.g. a full disk: the metrics matter more
            for f in (out / "figures").glob("*.png"):
                f.unlink(missing_ok=True)       # a half-written figure would take their room
            metrics["figures"] = f"not written: {write_problem(out / 'figures', e)}"
    flat, full = for_disk(metrics)
    try:
        write_json_atomic(out / CHANNELS_FILE, full)
    except OSError as e:          # a full disk: the metrics matter more
        flat["channels_file"] = f"not written: {write_problem(out / CHANNELS_FILE, e)}"
    _write(out / "metrics.json", flat)   # last: marks the run complete
    return metrics


def _write(path: Path, data: dict) -> None:
    try:
        write_json_atomic(path, data)
    except OSError as e:
        raise OutputError(f"{write_problem(path, e)}: no {path.name}") from None


MISS_WARN = 0.10     # a share of missed deadlines worth a note in the summary


def summary(metrics: dict) -> str:
    """A few lines for the terminal."""
    def f(v, scale=1.0, fmt=".3g"):
        return "n/a" if v is None else format(v * scale, fmt)
    o = metrics["objectives"]
    runner = metrics.get("runner", {})
    nodes = runner.get("nodes", {})
    lines = []
    if runner.get("missing"):
        lines.append(f"INCOMPLETE (no {', '.join(runner['missing'])}): metrics over the rows recorded")
    elif runner.get("kind") == "lockstep" and not runner.get("complete", True):
        lines.append(f"INCOMPLETE (stopped at t = {metrics['duration_s']:.3f} s): metrics over the rows recorded")
    lost = [v["exit"]["message"] for v in nodes.values() if (v.get("exit") or {}).get("code") == 6]
    lines += [f"{'STOPPED EARLY' if lost else 'within limits' if metrics['within_limits'] else 'LEFT ITS LIMITS'}; "
              f"x_s nrmse {f(o['x_s']['nrmse'])}, "
              f"F_e nrmse {f(o['F_e']['nrmse'])}, max|S| {f(metrics['sliding']['max_abs_S'])}"]
    for n, t in metrics.get("timing", {}).items():
        lines.append(f"  {n:5s} period error p50 {f(t['period_error_p50_s'], 1e3, '.3f')} ms, "
                     f"p99 {f(t['period_error_p99_s'], 1e3, '.3f')} ms, max {f(t['period_error_max_s'], 1e3, '.2f')} ms, "
                     f"deadline misses {t['deadline_misses']}")
    lines += [f"  stopped: {m}" for m in lost]
    late = {n: v["deadline_misses"] / v["ticks"] for n, v in nodes.items() if v.get("ticks")}
    if late and max(late.values()) > MISS_WARN:
        lines.append(f"  note: the loops missed up to {100 * max(late.values()):.0f}% of their deadlines; a late tick "
                     "sends its state late, which adds to that channel's delay, so this run may differ from the "
                     "lock-step runner: lower the rate, give each node a core, or use --rt-priority "
                     "(docs/multiprocess.md)")
    for n, v in nodes.items():
        if (v.get("stalls") or {}).get("count"):
            lines.append(f"  note: {n} stalled {v['stalls']['count']} time(s) and resynchronised to the clock: "
                         f"{v['stalls']['ticks_skipped']} ticks skipped, never replayed (timing.resync_after)")
    lines += channel_lines(metrics.get("channels", {}))
    return "\n".join(lines)


def nrmse_between(a: np.ndarray, b: np.ndarray) -> float | None:
    """RMS of |a - b| over the peak-to-peak range of b (largest axis range); (n, k) arrays."""
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    span = float(np.max(np.ptp(b, axis=0))) if n else 0.0
    if span <= 0:
        return None
    return float(np.sqrt(np.mean(np.linalg.norm(a - b, axis=1) ** 2)) / span)
