"""The closed loops realise the desired impedances (eqs. 10-11, 14) and the sliding surface
stays in its boundary layer; nothing in the controllers or observers depends on a delay."""

import dataclasses

import numpy as np
import pytest

from dualtele.io.timeseries import vec
from dualtele.runtime.lockstep import build_nodes, run

QUIET = ["m1.force_source=sensor", "m2.force_source=sensor", "timing.duration=6",
         "m1.noise.position=0", "m1.noise.velocity=0", "m2.noise.position=0", "m2.noise.velocity=0"]


@pytest.fixture(scope="module")
def sensor_run():
    from dualtele.config import load_config
    from conftest import CONFIGS
    # unfiltered measured acceleration (200 Hz cutoff at 1 kHz): the law as written, with true forces
    cfg = load_config(CONFIGS / "paper" / "exp2_soft_1khz.yaml",
                      QUIET + ["m1.noise.acc_cutoff=200", "m2.noise.acc_cutoff=200",
                               "m1.operator.rest.y={kind: sine, amplitude: 0.01, freq: 0.7}"])
    return cfg, run(cfg)


def test_masters_realise_their_desired_impedance(sensor_run):
    cfg, r = sensor_run
    Ts = cfg.timing.Ts
    for m in ("m1", "m2"):
        d = r.data[m]
        x, xd, fh, rr = vec(d, "x"), vec(d, "xd"), vec(d, "F_h"), vec(d, "r")
        xdd = np.gradient(xd, Ts, axis=0)
        p = getattr(cfg, m).impedance
        res = p.M * xdd + p.B * xd + p.K * x - (fh - rr)
        w = d["t"] > 1.0
        res_rms = np.sqrt(np.mean(res[w] ** 2))
        fh_rms = np.sqrt(np.mean(fh[w] ** 2))
        # The hand-force sample the controller uses is one tick old, and xdd comes from a
        # finite difference: the residual of M_d xdd + B_d xd + K_d x = F_h - r stays below
        # 5% of the hand force (measured: ~2-3%).
        assert fh_rms > 0.02
        assert res_rms < 0.05 * fh_rms, (m, res_rms, fh_rms)


def test_slave_realises_eq14_and_stays_in_the_boundary_layer(sensor_run):
    cfg, r = sensor_run
    Ts = cfg.timing.Ts
    s = r.data["slave"]
    e, fe, xs = vec(s, "e"), vec(s, "F_e"), vec(s, "x")
    P = cfg.slave.impedance
    # the ideal error of eq. 14 driven by the same measured F_e, from rest
    ei, vi, E = np.zeros(2), np.zeros(2), np.empty_like(e)
    for k in range(len(e)):
        E[k] = ei
        vi = vi + Ts * (-fe[k] - P.B * vi - P.K * ei) / P.M
        ei = ei + Ts * vi
    dev = np.sqrt(np.mean((e - E) ** 2))
    # eq. 14 holds up to sampling effects (F_e one tick old in the computed torque, the
    # finite-difference acceleration half a tick late): the slave's error, itself only ~0.1 mm
    # here, follows the ideal impedance error to within 35% of its rms and to 0.5% of the
    # slave's travel (measured: 21% and 0.1%)
    assert dev < 0.35 * np.sqrt(np.mean(e ** 2)), dev
    assert dev < 0.005 * np.max(np.ptp(xs, axis=0))
    S = vec(s, "S")
    assert np.max(np.abs(S)) < 0.01 * cfg.slave.phi     # far inside the boundary layer


def test_default_paper_runs_keep_S_inside_the_boundary_layer(paper):
    cfg = paper("exp1", "timing.duration=8")
    r = run(cfg)
    assert r.metrics["within_limits"]
    assert r.metrics["sliding"]["max_abs_S"] < cfg.slave.phi


def _core_params(cfg):
    _, nodes = build_nodes(cfg)
    out = {}
    for name, n in nodes.items():
        out[name] = (n.params, n.obs_model, getattr(n, "beta", None))
    return out


def test_controllers_and_observers_take_no_delay(paper):
    """The same parameter objects arise for d = 0 and d = 0.4 s, and they hold no delay."""
    a = _core_params(paper("exp1_1khz", "delays.d1=0", "delays.d2=0", "delays.d3=0"))
    b = _core_params(paper("exp1_1khz", "delays.d1=0.4", "delays.d2=0.4", "delays.d3=0.4"))
    for name in a:
        pa, oa, ba = a[name]
        pb, ob, bb = b[name]
        assert pa == pb and ba == bb
        for f in dataclasses.fields(oa):
            va, vb = getattr(oa, f.name), getattr(ob, f.name)
            assert (va is None and vb is None) or np.array_equal(va, vb)
        names = {f.name.lower() for f in dataclasses.fields(pa)} | {f.name.lower() for f in dataclasses.fields(oa)}
        assert not any("delay" in n or n in ("d1", "d2", "d3") for n in names)
    # and the same objects run under both: both runs stable
    for d in ("0", "0.4"):
        r = run(paper("exp2_soft", f"delays.d1={d}", f"delays.d2={d}", f"delays.d3={d}", "timing.duration=6"))
        assert r.metrics["within_limits"], d


def test_model_acceleration_feedforward_diverges_and_default_does_not(paper):
    """The spec's sampled-data caution: the literal eq. 20 (model a_mi) diverges at 1 kHz with
    experiment 1's inertial environment; the measured acceleration keeps it stable."""
    bad = run(paper("exp1_1khz", "slave.feedforward=model", "timing.duration=6"))
    assert bad.metrics["within_limits"] is False
    assert bad.metrics["diverged"]
    good = run(paper("exp1_1khz", "timing.duration=6"))
    assert good.metrics["within_limits"] is True
    assert good.metrics["objectives"]["x_s"]["max"] < 0.01      # slave within 1 cm of x_sd
