"""The Kalman force observer estimates the operator's hand force (eqs. 36-49)."""

import numpy as np
import pytest

from dualtele.config import ObserverCfg, build_config
from dualtele.estimation.kalman import initial_state, make_observer, observer_step, steady_gain
from dualtele.io.timeseries import vec
from dualtele.runtime.lockstep import run

NOISE = {"position": 1e-5, "velocity": 1e-4}     # encoder-level noise, as in the paper configs


def _hand_run(force_profile: dict, seed=3):
    """Master 1 held by an operator who pushes with F*(t) along x into a stiff environment, so
    that the hand force on the stylus is substantial (it balances the reflected F_e)."""
    cfg = build_config({
        "timing": {"Ts": 0.001, "duration": 5.0, "seed": seed},
        "delays": {"d1": 0.1, "d2": 0.1, "d3": 0.1},
        "m1": {"noise": NOISE, "operator": {"force": {"x": force_profile}}},
        "m2": {"noise": NOISE},
        "env": {"M_e": 0.5, "B_e": 5.0, "K_e": 200.0},
    })
    r = run(cfg)
    assert r.metrics["within_limits"]
    m1 = r.data["m1"]
    late = m1["t"] >= 2.5                       # after convergence (observer time constant < 1 s)
    return vec(m1, "F_h")[late], vec(m1, "F_h_hat")[late]


def test_constant_hand_force_is_estimated():
    f, f_hat = _hand_run({"kind": "step", "t0": 0.5, "after": 2.0})
    err = np.sqrt(np.mean((f_hat - f) ** 2))
    level = np.mean(np.abs(f[:, 0]))
    assert level > 0.3                          # the scenario does load the hand
    # after convergence the estimate's rms error stays under 3% of the force with noise on
    assert err < 0.03 * level, (err, level)
    assert abs(np.mean(f_hat[:, 0]) - np.mean(f[:, 0])) < 0.01 * level


def test_sinusoidal_hand_force_is_estimated():
    f, f_hat = _hand_run({"kind": "sine", "amplitude": 1.5, "freq": 0.5})
    err = np.sqrt(np.mean((f_hat - f) ** 2))
    rms = np.sqrt(np.mean(f[:, 0] ** 2))
    assert rms > 0.2
    # a 0.5 Hz sine is well inside the observer's bandwidth: rms error under 5% of the signal's rms
    assert err < 0.05 * rms, (err, rms)


def test_steady_gain_is_where_the_filterpy_recursion_converges():
    cfg = ObserverCfg(gain="recursive")
    rec = make_observer(0.1, 0.1, 0.1, 1.0, 0.001, cfg)
    steady = steady_gain(rec.A, rec.Q, rec.R)
    from filterpy.kalman import KalmanFilter
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.Q, kf.R, kf.P = rec.A, rec.Q, rec.R, rec.P0.copy()
    kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    for _ in range(20000):
        kf.predict()
        kf.update(np.zeros((2, 1)))
    np.testing.assert_allclose(kf.K, steady, rtol=1e-6, atol=1e-9)


def test_recursive_and_steady_filters_agree_after_convergence():
    """The pure step with the full filterpy recursion lands on the steady-gain filter's estimate."""
    rng = np.random.default_rng(1)
    Ts = 0.001
    models = [make_observer(0.1, 0.1, 0.1, 1.0, Ts, ObserverCfg(gain=g)) for g in ("steady", "recursive")]
    states = [initial_state(m) for m in models]
    x = np.zeros(2)
    v = np.zeros(2)
    F = np.array([1.0, -0.5])
    for k in range(6000):
        a = (F - 0.1 * v - 0.1 * x) / 0.1
        v = v + Ts * a
        x = x + Ts * v
        zx, zv = x + 1e-5 * rng.standard_normal(2), v + 1e-4 * rng.standard_normal(2)
        states = [observer_step(m, s, np.zeros(2), zx, zv) for m, s in zip(models, states)]
    np.testing.assert_allclose(states[0].force, F, atol=0.02)
    np.testing.assert_allclose(states[1].force, states[0].force, atol=0.005)


@pytest.mark.parametrize("bad", [{"q_dF": 0}, {"r_x": -1}])
def test_observer_noise_must_be_positive(bad):
    from pydantic import ValidationError
    with pytest.raises(ValidationError):
        ObserverCfg(**bad)
