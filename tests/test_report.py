"""The terminal summary of a three-process run: it says when the loops fell behind."""

from dualtele.runtime.report import MISS_WARN, summary


def metrics(misses: dict[str, int], ticks: int = 1000) -> dict:
    return {"stable": True, "objectives": {"x_s": {"nrmse": 0.1}, "F_e": {"nrmse": 0.2}},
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
