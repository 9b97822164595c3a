"""The terminal summary of a three-process run: it says when the loops fell behind."""

from pathlib import Path

from dualtele.runtime.report import MISS_WARN, summary

ROOT = Path(__file__).resolve().parents[1]


def metrics(misses: dict[str, int], ticks: int = 1000) -> dict:
    return {"within_limits": True, "objectives": {"x_s": {"nrmse": 0.1}, "F_e": {"nrmse": 0.2}},
            "sliding": {"max_abs_S": 0.01},
            "runner": {"kind": "realtime", "nodes": {n: {"ticks": ticks, "deadline_misses": m} for n, m in misses.items()}}}


def test_summary_notes_missed_deadlines_only_past_the_threshold():
    at = int(MISS_WARN * 1000)
    quiet = summary(metrics({"m1": at, "m2": 0, "slave": 3}))
    assert "note:" not in quiet
    loud = summary(metrics({"m1": 5, "m2": at + 150, "slave": 3}))
    assert f"missed up to {100 * (at + 150) / 1000:.0f}% of their deadlines" in loud and "--rt-priority" in loud


def test_summary_of_a_lockstep_run_has_no_timing_note():
    m = metrics({})
    del m["runner"]
    assert "note:" not in summary(m)


def test_metrics_json_is_compact_and_says_within_limits(tmp_path):
    """A lock-step run's metrics.json: `within_limits` (never `stable`, which is the stability
    verdict's word), one flat record per channel, the full channel statistics in channels.json;
    the terminal line says "within limits"."""
    import json
    import subprocess
    import sys
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "dualtele", "run", "configs/smoke.yaml", "--out", str(out),
                        "--no-progress", "--set", "timing.duration=1.0", "--set", "output.figures=false"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "within limits;" in p.stdout and "stable" not in p.stdout.lower(), p.stdout
    text = (out / "metrics.json").read_text()
    m = json.loads(text)
    assert m["within_limits"] is True and "stable" not in m
    assert len(text.splitlines()) < 250, len(text.splitlines())
    full = json.loads((out / "channels.json").read_text())
    assert set(full) == set(m["channels"]) and len(full) == 6
    for name, c in m["channels"].items():
        assert all(not isinstance(v, (dict, list)) or k == "drops" for k, v in c.items()), (name, c)
        assert c["model"] == "constant" and c["accepted"] == full[name]["accepted"] > 0
        assert c["delay_p50_s"] == full[name]["p50"] and c["configured_s"] == full[name]["configured_s"]
