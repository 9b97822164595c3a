"""Run many lock-step experiments at once: `run_batch(cfgs)` packs the covered configs
(batch/pack.py), steps them in the compiled batched loop (batch/kernel.py) on numba's threads,
and returns one `RunResult` per config, in order, as `dualtele.runtime.lockstep.run(cfg)`
would (nothing written): the same recorded columns, the same `diverged` message and metrics.
A config the batch does not cover runs through the single-run lock-step runner instead.

Differences from a single run's result, none of which the sweep reads: `metrics["channels"]`
has per channel the messages accepted and dropped and the (constant) delay, not the
per-message statistics; `metrics["safety"]` has the counters (episodes, safe and limited
ticks, drops), not the guard's event log; `timing` gives the batch's wall time.
"""

from __future__ import annotations

import time

import numpy as np

from dualtele.batch import kernel as K
from dualtele.batch.pack import pack, unsupported
from dualtele.jit import compile_finished
from dualtele.topology import NODES, layout, peers

def buckets(ticks: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Runs into n buckets of about equal work, longest first onto the least loaded (LPT):
    (order, starts) for `run_buckets`."""
    n = max(1, min(n, len(ticks)))
    load = np.zeros(n)
    members: list[list[int]] = [[] for _ in range(n)]
    for r in np.argsort(-ticks, kind="stable"):
        b = int(np.argmin(load))
        members[b].append(int(r))
        load[b] += ticks[r]
    order = np.array([r for m in members for r in m], np.int64)
    starts = np.cumsum([0] + [len(m) for m in members]).astype(np.int64)
    return order, starts


def threads(n: int | None = None) -> int:
    """numba's thread count for the batch: n (capped at the pool's size), or all of them."""
    import numba
    top = numba.config.NUMBA_NUM_THREADS
    return top if n is None else max(1, min(int(n), top))


def execute(pk, n_threads: int | None = None) -> float:
    """Step every packed run to its end on `n_threads` of numba's threads (the calling thread
    lets go of the interpreter lock meanwhile); the wall time [s]."""
    import numba
    a = pk.args
    nt = threads(n_threads)
    order, starts = buckets(a["ir"][:, K.R_TICKS].astype(float), nt)
    saved = numba.get_num_threads()
    numba.set_num_threads(nt)
    try:
        t0 = time.perf_counter()
        K.run_buckets(order, starts, **a)
        pk.wall_s = time.perf_counter() - t0
        compile_finished()                 # a first batch compiles the batch kernel
    finally:
        numba.set_num_threads(saved)
    pk.threads = nt
    return pk.wall_s


def results(pk, metrics=True) -> list:
    """The RunResult of every run of an executed batch (metrics: a bool, or one per run)."""
    want = list(metrics) if isinstance(metrics, (list, tuple)) else [bool(metrics)] * len(pk.cfgs)
    timing = {"batch_runs": len(pk.cfgs), "batch_threads": pk.threads, "batch_wall_s": pk.wall_s}
    return [_result(pk, r, want[r], timing) for r in range(len(pk.cfgs))]


def run_batch(cfgs, metrics=True, n_threads: int | None = None, columns=None) -> list:
    """One RunResult per config (see the module's docstring). `metrics`: a bool, or one per
    config (False: only `diverged` and the runner's facts, for runs read for their time
    series alone, e.g. the free response). `columns`: None (every column, as a single run), or
    per config None or node -> the names to record (the others are not in `data`)."""
    from dualtele.runtime.lockstep import run
    cfgs = list(cfgs)
    want = list(metrics) if isinstance(metrics, (list, tuple)) else [bool(metrics)] * len(cfgs)
    out: list = [None] * len(cfgs)
    covered = [i for i, c in enumerate(cfgs) if unsupported(c) is None]
    for i in sorted(set(range(len(cfgs))) - set(covered)):
        out[i] = run(cfgs[i], out_dir=None, progress=False)
    if covered:
        pk = pack([cfgs[i] for i in covered], None if columns is None else [columns[i] for i in covered])
        execute(pk, n_threads)
        for i, res in zip(covered, results(pk, [want[i] for i in covered])):
            out[i] = res
    return out


def _result(pk, r: int, with_metrics: bool, timing: dict):
    from dualtele.runtime.lockstep import RunResult
    a, cfg = pk.args, pk.cfgs[r]
    ticks, rows, div_node, stop_node, stop_kind = (int(v) for v in a["res"][r])
    ts_ns = int(a["ir"][r, K.R_TS_NS])
    t_last = (ticks - 1) * ts_ns * 1e-9
    data = {}
    for i, n in enumerate(NODES):
        names = pk.columns[r][i]
        off = int(a["out_off"][r, i])
        block = a["out"][off:off + rows * len(names)].reshape(rows, len(names))
        data[n] = {name: block[:, c] for c, name in enumerate(names)}
    diverged = None
    if div_node >= 0:                                      # the row that left the limits: the node's last
        last = a["row"][r, div_node, :len(layout(NODES[div_node]))]
        diverged = f"t = {t_last:.3f} s: {pk.checks[r][div_node](last)}"
    stop = None
    if stop_node >= 0:
        n = NODES[stop_node]
        if stop_kind == K.STOP_STALE:
            stop = (f"t = {t_last:.3f} s: {n}: stale peer data for {cfg.safety.lost_hold:g} s "
                    f"(safety.stale_gap {cfg.safety.stale_gap:g} s, safety.on_stale = stop)")
        else:
            stop = (f"t = {t_last:.3f} s: {n}: lost peer (nothing received within safety.first_message_timeout = "
                    f"{cfg.safety.first_message_timeout:g} s of t = 0); held safe, stopped")
    if with_metrics:
        from dualtele.io.metrics import compute_metrics
        m = compute_metrics(data, cfg.limits.warmup, cfg.hash(), diverged, cfg.limits.saturation)
        if stop:                       # cut short by the guard, as runtime/lockstep.py says
            m["within_limits"] = False
    else:
        m = {"diverged": diverged}
    cnt = a["cnt"][r]
    channels, safety = {}, {"stop": stop}
    received = ticks - 1 if diverged else ticks            # a diverged run's last tick is never delivered
    for i, n in enumerate(NODES):
        drops = 0
        for q, p in enumerate(peers(n)):
            acc, drop = int(cnt[i, K.C_ACCEPTED + 2 * q]), int(cnt[i, K.C_DROPPED + 2 * q])
            d = a["dns"][r, i, q] * 1e-9
            channels[f"{p}->{n}"] = {"received": received, "accepted": acc, "dropped": drop,
                                     **({"mean": d, "p50": d, "p99": d, "max": d} if acc else {})}
            drops += drop
        safety[n] = {"episodes": int(cnt[i, K.C_EPISODES]), "safe_ticks": int(cnt[i, K.C_SAFE_TICKS]),
                     "limited_ticks": int(cnt[i, K.C_LIMITED]), "dropped": drops}
    m["channels"] = channels
    m["runner"] = {"kind": "batch", "ticks": ticks, **timing}
    m["safety"] = safety
    return RunResult(m, data, None, {"ticks": ticks, **timing})
