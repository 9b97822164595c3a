"""The free-response stability verdict: excite the loop once, let it go, measure how fast it
grows or decays, and say "stable", "unstable" or "undecided" with a confidence interval.

A scenario run (the operators' intents of the config) is the wrong thing to judge stability
by: while an operator is still moving, the response to that motion reads as growth, and a run
that ends early hides a slow divergence. So the verdict comes from a run of the same loop with

* the operators' intents replaced by :data:`EXCITATION`: a 0.1 s force pulse on each master
  (``F*`` of eq. 3; the hands' rest positions stay at home), in different directions on the
  two masters so that every mode of the pair (common and differential, x and y) is excited,
  starting once the law has ramped in (``safety.ramp_in``), and nothing after it;
* sensor noise off (noise is an input that would keep exciting the loop and bury the decay of
  a stable one at its noise floor) and the environment's rest position at the slave's home, so
  that the home pose is the equilibrium the response returns to;
* a replayed hand (``device.driver: replay``, docs/operators.md) replaced by the scripted
  operator with the same hand (its M_h, B_h, K_h; B_h = K_h = 0 for ``what: force``): a
  recording is an intent like the scripted one, and left in place it keeps driving its master
  (the recorded motion, then its last force and position held), so the pulse never reaches
  that master and the response settles off home at a constant size (a growth rate of zero,
  undecided however long the run); the verdict says so in ``note``;
* everything else, the law, observers, filters, delays, limits, as configured.

The growth rate is the least-squares slope of the log of a windowed RMS of the whole state
(positions, velocities, force estimates, S, each scaled to a common size) after the pulse and
one loop round trip. Its 95 % confidence interval widens the regression's standard error for
the windows' serial correlation (an AR(1) factor) and by half the difference between the
slopes of the first and second halves of the fit (a loop whose slow modes have not yet taken
over bends on a log plot). The verdict is confident only when the interval excludes zero.

**Run length.** Not ``timing.duration``: the first run lasts ``t_pulse + max(16 L, 12 s)``
with ``L`` the longest loop round trip (``max(2 d1, 2 d2, 2 d3, d1 + d2 + d3)``); while
undecided, the next run is twice as long, and long enough for ``5 / |rate|`` seconds of fit
(five e-folds at the fitted rate), up to ``t_pulse + max(64 L, 80 s)``. A run that leaves the
configured limits is unstable; the fit ends at the first force/torque saturation after the
pulse, or at the first window whose RMS is below 1e-9 of the largest (roundoff below that; such
a run is stable).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from dualtele.config import base_dir_of, build_config, to_plain
from dualtele.runtime.lockstep import run as run_lockstep
from dualtele.topology import layout

EXCITATION = {
    "width_s": 0.1,                     # pulse length
    "amplitude_N": 0.5,                 # per unit direction component
    "m1": (1.0, 0.5),                   # direction of the pulse on master 1 (x, y)
    "m2": (-0.5, 1.0),                  # master 2: the pair's common and differential modes both excited
    "after_ramp_s": 0.05,               # the pulse starts this long after safety.ramp_in
}
SCALES = {"x": 1e-3, "xd": 1e-2, "F_h_hat": 0.1, "F_e_hat": 0.1, "S": 1e-2}   # m, m/s, N, N, m/s
CONFIDENCE = 0.95
DECAY_FLOOR = 1e-9
MIN_WINDOWS = 8
SETTLED = 0.01                          # an undecided fit whose windowed RMS changed less (log) settled off home


def round_trip(cfg) -> float:
    d1, d2, d3 = cfg.delays.d1, cfg.delays.d2, cfg.delays.d3
    return max(2 * d1, 2 * d2, 2 * d3, d1 + d2 + d3)


def pulse_times(cfg) -> tuple[float, float]:
    Ts = cfg.timing.Ts
    t0 = math.ceil((cfg.safety.ramp_in + EXCITATION["after_ramp_s"]) / Ts - 1e-9) * Ts
    t1 = t0 + round(EXCITATION["width_s"] / Ts) * Ts
    return t0, t1


def run_lengths(cfg) -> tuple[float, float]:
    """(first, longest) simulated length [s] of the free response."""
    L = round_trip(cfg)
    t1 = pulse_times(cfg)[1]
    return t1 + max(16 * L, 12.0), t1 + max(64 * L, 80.0)


def replayed_hands(cfg) -> tuple[str, ...]:
    """The masters whose hand a recording drives (the free response replaces it)."""
    return tuple(m for m in ("m1", "m2") if getattr(cfg, m).device.driver == "replay")


def free_response_config(cfg, duration: float):
    """``cfg`` with the excitation instead of the operators' intents, no noise, ``duration`` s."""
    data = to_plain(cfg)
    t0, t1 = pulse_times(cfg)
    amp = EXCITATION["amplitude_N"]
    for m in ("m1", "m2"):
        op = data[m]["operator"]
        if m in replayed_hands(cfg):          # the scripted hand at rest, as the replay's hand
            if data[m]["device"]["replay"]["what"] == "force":
                op.update(B_h=0.0, K_h=0.0)   # a recorded force alone: a pure force source
            data[m]["device"].update(driver="sim", replay=None)
        op["rest"] = {"x": {"kind": "constant", "value": 0.0}, "y": {"kind": "constant", "value": 0.0}}
        op["force"] = {ax: {"kind": "step", "t0": t0, "t1": t1, "before": 0.0, "after": amp * c}
                       for ax, c in zip("xy", EXCITATION[m])}
        data[m]["noise"].update(position=0.0, velocity=0.0, force=0.0)
    data["slave"]["noise"].update(position=0.0, velocity=0.0, force=0.0)
    data["env"]["x_e0"] = [0.0, 0.0]
    data["timing"]["duration"] = float(duration)
    data["output"]["decimate"] = max(1, int(round(0.01 / cfg.timing.Ts)))      # ~100 Hz is plenty here
    fr = build_config(data, f"{cfg.name} (free response)", base_dir_of(cfg))
    fr._base_dir = base_dir_of(cfg)
    return fr


def judged_columns(node: str) -> list[str]:
    """The columns of a node's time series that `judge` reads (a batched runner records only
    these for a free-response run)."""
    names = layout(node).names
    return ["t", "saturated"] + [c for sig in SCALES for ax in ("x", "y") if (c := f"{sig}_{ax}") in names]


def state_norm(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(t, y): the scaled Euclidean norm of every recorded state the loop has, per row."""
    t = np.asarray(data["slave"]["t"], float)
    acc = np.zeros_like(t)
    for node, cols in data.items():
        for sig, scale in SCALES.items():
            for ax in ("x", "y"):
                c = f"{sig}_{ax}"
                if c in cols:
                    v = np.asarray(cols[c], float)[: len(t)] / scale
                    acc[: len(v)] += v * v
    return t, np.sqrt(acc)


def _ar1_inflation(r: np.ndarray) -> float:
    if len(r) < 4 or not np.any(r):
        return 1.0
    rho = float(np.sum(r[1:] * r[:-1]) / np.sum(r * r))
    rho = min(max(rho, 0.0), 0.9)
    return math.sqrt((1 + rho) / (1 - rho))


def fit_growth(t: np.ndarray, y: np.ndarray, t_start: float, window: float) -> dict | None:
    """Slope of log(windowed RMS of y) from ``t_start`` on, with its confidence interval
    (``t`` ascending: a run's time column)."""
    keep = (t >= t_start) & np.isfinite(y)
    t, y = t[keep], y[keep]
    if len(t) < 2:
        return None
    n = int((t[-1] - t[0]) // window)
    tc, ly = [], []
    i_n = np.arange(n)
    for i, rms in zip(i_n.tolist(), _window_rms(t, y, t[0] + i_n * window, t[0] + (i_n + 1) * window)):
        if rms is not None and rms > 0:
            tc.append(t[0] + (i + 0.5) * window)
            ly.append(math.log(rms))
    if len(tc) < MIN_WINDOWS:
        return None
    tc, ly = np.array(tc), np.array(ly)
    X = np.c_[np.ones_like(tc), tc - tc.mean()]
    coef, *_ = np.linalg.lstsq(X, ly, rcond=None)
    r = ly - X @ coef
    dof = len(tc) - 2
    se = math.sqrt(float(r @ r) / dof / float(np.sum((tc - tc.mean()) ** 2))) * _ar1_inflation(r)
    half = len(tc) // 2
    s1 = float(np.polyfit(tc[:half], ly[:half], 1)[0]) if half >= 3 else coef[1]
    s2 = float(np.polyfit(tc[half:], ly[half:], 1)[0]) if len(tc) - half >= 3 else coef[1]
    hw = _t_quantile(dof) * se + abs(s1 - s2) / 2
    g = float(coef[1])
    return {"rate": g, "lo": g - hw, "hi": g + hw, "windows": len(tc), "from": float(tc[0] - window / 2),
            "to": float(tc[-1] + window / 2), "change": float(ly[-1] - ly[0])}


@functools.lru_cache(maxsize=256)
def _t_quantile(dof: int) -> float:
    from scipy.stats import t as student
    return float(student.ppf(0.5 + CONFIDENCE / 2, dof))


def _window_rms(t: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list:
    """RMS of y over each window lo[i] <= t < hi[i] (None: no sample in it), ``t`` ascending:
    each window is the slice between its edges' sorted positions."""
    a, b = np.searchsorted(t, lo, "left"), np.searchsorted(t, hi, "left")
    return [float(np.sqrt(np.mean(y[i:j] ** 2))) if j > i else None for i, j in zip(a.tolist(), b.tolist())]


def _floor_time(t, y, t0: float, window: float) -> float | None:
    """Start of the first window after t0 whose RMS is below DECAY_FLOOR of the largest."""
    edges = np.arange(t0, t[-1] if len(t) else t0, window)
    rms = np.array([np.nan if r is None else r for r in _window_rms(t, y, edges, edges + window)])
    if not np.any(rms > 0):
        return None
    low = np.nonzero(rms < DECAY_FLOOR * np.nanmax(rms))[0]
    return float(edges[low[0]]) if len(low) else None


def judge(res, L: float, t_pulse_end: float) -> dict:
    """The verdict from one finished free-response run (``res`` from lockstep.run)."""
    t, y = state_norm(res.data)
    diverged = res.metrics.get("diverged")
    end = len(t)
    sat = np.zeros(len(t), bool)
    for node in res.data.values():
        if "saturated" in node:
            s = np.asarray(node["saturated"], float)[: len(t)] > 0
            sat[: len(s)] |= s
    after = t > t_pulse_end
    hit = np.nonzero(sat & after)[0]
    saturated_at = float(t[hit[0]]) if len(hit) else None
    if len(hit):
        end = hit[0]
    window = max(L, 1.0)
    floor_at = _floor_time(t[:end], y[:end], t_pulse_end, window)
    if floor_at is not None:
        end = int(np.searchsorted(t, floor_at))
    t_start = t_pulse_end + L + 0.25 * max(0.0, (t[end - 1] if end else 0.0) - t_pulse_end - L)
    fit = fit_growth(t[:end], y[:end], t_start, window) if end else None
    out = {"verdict": "undecided", "growth_rate": None, "growth_lo": None, "growth_hi": None,
           "duration_s": float(t[-1]) if len(t) else 0.0, "diverged": diverged, "saturated_at": saturated_at,
           "windows": 0, "fit_from": None, "fit_to": None}
    if fit is not None:
        out.update(growth_rate=fit["rate"], growth_lo=fit["lo"], growth_hi=fit["hi"], windows=fit["windows"],
                   fit_from=fit["from"], fit_to=fit["to"])
    if diverged:
        out["verdict"] = "unstable"
        out["reason"] = f"diverged ({diverged})"
    elif floor_at is not None and saturated_at is None:
        out["verdict"] = "stable"
        out["reason"] = f"decayed to {DECAY_FLOOR:g} of its peak by t = {floor_at:.2f} s"
    elif fit is None:
        out["reason"] = "too short a window after the pulse to fit a rate"
    elif fit["lo"] > 0:
        out["verdict"] = "unstable"
        out["reason"] = "growth rate above zero at 95% confidence" + (
            f" (fit before force/torque saturation at t = {saturated_at:.2f} s)" if saturated_at else "")
    elif fit["hi"] < 0:
        out["verdict"] = "stable"
        out["reason"] = "growth rate below zero at 95% confidence"
    elif abs(fit["change"]) < SETTLED:
        out["reason"] = (f"settled off home: its size changed by less than {100 * SETTLED:g}% over "
                         f"{fit['to'] - fit['from']:.0f} s, neither growing nor decaying (an equilibrium away from "
                         f"home, e.g. a position drift or a held input)")
    else:
        out["reason"] = "the rate's confidence interval contains zero"
    return out


class FreeResponse:
    """The run-length rule as a plan: ask it for the next config to run, feed it the result,
    until it has a verdict. Runners that step many runs together (a batched backend) drive
    many plans at once; :func:`free_response` drives one with the lock-step runner."""

    def __init__(self, cfg, max_runs: int = 4):
        self.cfg, self.max_runs = cfg, max_runs
        self.L = round_trip(cfg)
        self.t_end = pulse_times(cfg)[1]
        self.T, self.T_max = run_lengths(cfg)
        self.runs: list[float] = []
        self.result: dict | None = None

    def next_config(self):
        """The config of the next run, or None once decided (or out of runs)."""
        return None if self.result is not None else free_response_config(self.cfg, self.T)

    def feed(self, res) -> None:
        out = judge(res, self.L, self.t_end)
        self.runs.append(round(self.T, 6))
        if out["verdict"] == "undecided" and self.T < self.T_max and len(self.runs) < self.max_runs:
            g = out["growth_rate"]
            need = self.t_end + self.L + 5.0 / abs(g) * 4 / 3 if g else self.T_max   # 5 e-folds in the fitted 3/4
            self.T = min(self.T_max, max(self.t_end + 2 * (self.T - self.t_end), need))
            return
        out["runs_s"] = self.runs
        if hands := replayed_hands(self.cfg):
            out["note"] = f"{' and '.join(hands)}: replayed hand replaced by the scripted operator's (no recorded intent)"
        out["excitation"] = dict(EXCITATION, t0=pulse_times(self.cfg)[0])
        self.result = out


def free_response(cfg, runner=None, max_runs: int = 4) -> dict:
    """Run the free response of ``cfg`` as long as the rule needs and judge it.

    ``runner(cfg) -> RunResult`` defaults to the lock-step runner (nothing written)."""
    if runner is None:

        def runner(c):
            return run_lockstep(c, out_dir=None, progress=False)
    plan = FreeResponse(cfg, max_runs)
    while (c := plan.next_config()) is not None:
        plan.feed(runner(c))
    return plan.result
