"""The benchmarks' "issue 19 targets" verdicts: the logic that turns measured figures into
met / NOT met (no timing here: the figures are given)."""

from __future__ import annotations

import importlib.util
import types

from conftest import ROOT


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _sweep_figures(n=24, batch=24, ratio=30.0, same=True):
    return {"n": n, "pool_s": ratio, "batch_s": 1.0, "ratio": ratio, "same": same,
            "ran_on": {"batch": batch, "processes": n - batch}, "all_batched": batch == n}


def test_sweep_points_the_pool_ran_do_not_count_as_batched(capsys):
    sw = _script("bench_sweep")
    rows = [{"backend": "batch"}, {"backend": None}, {"backend": "batch"}, {}]
    assert sw.ran_on(rows) == {"batch": 2, "processes": 2}
    sw.print_targets({"schemes": _sweep_figures(batch=23), "wifi": _sweep_figures()})
    out = {line.split("  ")[1].strip(): line for line in capsys.readouterr().out.splitlines()[1:]}
    assert "NOT met (some points ran on the pool)" in out[sw.TARGETS["schemes"][0]]
    assert out[sw.TARGETS["wifi"][0]].rstrip().endswith(" met")
    assert "not measured" in out[sw.TARGETS["big"][0]]


def test_sweep_target_needs_rows_equal_to_the_pools(capsys):
    sw = _script("bench_sweep")
    sw.print_targets({"wifi": _sweep_figures(same=False), "big": _sweep_figures(n=49, batch=49, ratio=49.0)})
    out = capsys.readouterr().out
    assert "NOT met (rows differ from the pool's)" in out
    assert out.count("NOT met") == 2          # wifi (rows), big (49x < 50x); schemes: not measured, no verdict
    assert "not measured" in out


def test_realtime_agreement_needs_five_runs(capsys):
    rt = _script("bench_realtime")
    worst = {"work_p50_us": 15.0, "work_p99_us": 90.0, "ticks": 1000, "deadline_misses": 0}
    q = {"mesh_p99": 1.2, "mesh_p50": 1.1, "bare_p99": 1.0, "raw_p50": 2.0}
    ags = [{"nrmse_x": 0.002, "nrmse_F_e": 0.003}] * 3
    rt.print_targets(types.SimpleNamespace(rt_priority=0), worst, q, ags)
    lines = [x for x in capsys.readouterr().out.splitlines() if "twin agreement" in x]
    assert len(lines) == 1 and "fewer than 5 runs" in lines[0] and lines[0].rstrip().endswith("NOT met")
    rt.print_targets(types.SimpleNamespace(rt_priority=0), worst, q, ags + ags[:2])
    out = capsys.readouterr().out
    assert "NOT met" not in out.split("earlier targets")[0]
