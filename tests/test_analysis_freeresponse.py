"""The free-response verdict: the excitation config, the growth fit and its interval, the
three-way verdict, and the run-length rule (tied to the delays, not timing.duration)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dualtele.analysis import freeresponse as FR
from dualtele.config import build_config


def base(**kw):
    d = {"timing": {"Ts": 0.01, "duration": 3.0}, "delays": {"d1": 0.4, "d2": 0.2, "d3": 0.5},
         "m1": {"noise": {"position": 1e-5, "velocity": 1e-4, "acc_cutoff": 3.0},
                "operator": {"rest": {"x": {"kind": "sine", "amplitude": 0.02, "freq": 0.3}}}},
         "m2": {"operator": {"force": {"y": {"kind": "step", "t0": 1.0, "after": 3.0}}}},
         "env": {"x_e0": [0.01, 0.0]}}
    d.update(kw)
    return build_config(d)


def fake_run(t, y, diverged=None):
    """A finished run whose only moving signal is the slave's x position, y(t)."""
    z = np.zeros_like(t)
    return SimpleNamespace(metrics={"diverged": diverged},
                           data={"slave": {"t": t, "x_x": y, "x_y": z}, "m1": {"t": t, "x_x": z}})


def test_excitation_replaces_the_intents_and_nothing_else():
    cfg = base()
    fr = FR.free_response_config(cfg, 30.0)
    t0, t1 = FR.pulse_times(cfg)
    assert t0 >= cfg.safety.ramp_in and t1 - t0 == pytest.approx(0.1)
    assert fr.timing.duration == 30.0 and fr.env.x_e0 == (0.0, 0.0)
    for m, (cx, cy) in (("m1", FR.EXCITATION["m1"]), ("m2", FR.EXCITATION["m2"])):
        op = getattr(fr, m).operator
        assert op.rest.x.kind == op.rest.y.kind == "constant" and op.rest.x.value == 0
        assert (op.force.x.t0, op.force.x.t1) == (t0, t1)
        assert op.force.x.after == FR.EXCITATION["amplitude_N"] * cx and op.force.y.after == FR.EXCITATION["amplitude_N"] * cy
        assert getattr(fr, m).noise.position == getattr(fr, m).noise.velocity == 0
    assert fr.m1.noise.acc_cutoff == 3.0 and fr.delays == cfg.delays and fr.m1.impedance == cfg.m1.impedance


def test_run_length_follows_the_delays_not_the_duration():
    a, b = base(), base(timing={"Ts": 0.01, "duration": 60.0})
    assert FR.run_lengths(a) == FR.run_lengths(b)
    L = FR.round_trip(a)
    assert L == pytest.approx(1.1)                       # d1 + d2 + d3 is the longest loop here
    first, longest = FR.run_lengths(a)
    assert first == pytest.approx(FR.pulse_times(a)[1] + 17.6) and longest > 4 * first
    long_delays = base(delays={"d1": 1.5, "d2": 1.5, "d3": 1.5})
    assert FR.run_lengths(long_delays)[0] > 70


@pytest.mark.parametrize("rate", [-0.3, -0.02, 0.04])
def test_fit_recovers_the_rate_of_a_beating_envelope(rate):
    """A mode beating with a faster one: the interval holds the true rate and is narrow."""
    t = np.arange(0, 60, 0.01)
    y = np.exp(rate * t) * np.sin(2 * np.pi * 0.55 * t) + 0.3 * np.exp((rate - 0.4) * t) * np.sin(2 * np.pi * 9 * t)
    f = FR.fit_growth(t, np.abs(y), 5.0, window=1.2)
    assert f["lo"] < rate < f["hi"] and f["hi"] - f["lo"] < 0.02


@pytest.mark.parametrize("rate, verdict", [(-0.1, "stable"), (0.0, "undecided"), (0.08, "unstable")])
def test_verdict_is_confident_only_when_the_interval_excludes_zero(rate, verdict):
    t = np.arange(0, 20, 0.01)
    rng = np.random.default_rng(3)
    wobble = 1 + 0.2 * np.sin(2 * np.pi * 0.45 * t + 1) + 0.05 * rng.standard_normal(len(t))
    y = 1e-3 * np.exp(rate * t) * np.sin(2 * np.pi * 1.3 * t) * wobble
    out = FR.judge(fake_run(t, y), L=1.0, t_pulse_end=0.3)
    assert out["verdict"] == verdict
    assert out["growth_lo"] <= out["growth_rate"] <= out["growth_hi"]
    # the reason names the quantity the verdict and the CSV give: the growth rate, with its sign
    want = {"stable": "growth rate below zero", "unstable": "growth rate above zero", "undecided": "contains zero"}
    assert want[verdict] in out["reason"] and "decay rate" not in out["reason"], out["reason"]


def test_a_run_that_left_the_limits_is_unstable_and_a_vanished_one_stable():
    t = np.arange(0, 20, 0.01)
    grow = 1e-3 * np.exp(0.5 * t) * np.sin(5 * t)
    assert FR.judge(fake_run(t, grow, diverged="t = 19 s: slave: |x| beyond"), 1.0, 0.3)["verdict"] == "unstable"
    fast = 1e-3 * np.exp(-4 * t) * np.sin(5 * t)           # gone below 1e-9 of its peak within 6 s
    out = FR.judge(fake_run(t, fast), 1.0, 0.3)
    assert out["verdict"] == "stable" and "decayed" in out["reason"]


def test_undecided_runs_are_extended_up_to_the_longest_length():
    cfg = base()
    seen = []

    def runner(c):
        seen.append(c.timing.duration)
        t = np.arange(0, c.timing.duration, 0.01)
        return fake_run(t, 1e-3 * np.sin(2 * np.pi * 0.8 * t))      # neither grows nor decays
    out = FR.free_response(cfg, runner=runner)
    first, longest = FR.run_lengths(cfg)
    assert out["verdict"] == "undecided" and seen[0] == pytest.approx(first)
    assert all(b > a for a, b in zip(seen, seen[1:])) and max(seen) <= longest + 1e-9
    assert len(seen) >= 2 and out["runs_s"] == [round(s, 6) for s in seen]
    assert math.isclose(out["growth_rate"], 0.0, abs_tol=0.01)
