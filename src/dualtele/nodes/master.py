"""Master node: one compiled tick over the node's signal vector — arm terms, the force
observer, the acceleration estimate, the impedance law, the safe-mode blend — and the device
read and commanded around it. The same object runs in the lock-step runner and in a process.

The tick reads what the inbox last wrote into the vector's received blocks (zeros before a
first message) and writes every own signal of the vector (topology.py), the message payload
included. Parameters (`P_*`) and state (`S_*`) are flat vectors packed at start-up.
"""

from __future__ import annotations

import numpy as np

from dualtele.config import Experiment
from dualtele.control.master import MasterParams, master_law, reflected_weights
from dualtele.devices.interfaces import OBS_F, OBS_Q, OBS_QD, OBS_X, OBS_XD, MasterDevice
from dualtele.devices.rr import N_TERMS, rr_terms
from dualtele.devices.sim import arm_terms
from dualtele.estimation.differentiator import D_A, N_DIFF, diff_update, lowpass_coefficient
from dualtele.estimation.kalman import initial_state, make_observer, observer_update
from dualtele.jit import kernel
from dualtele.nodes.common import (MASTER_TAIL, index_table, pack_observer, sense, stop_fade, warm_tick,
                                   write_master_tail, write_sensed)
from dualtele.safety import SafetyGuard
from dualtele.safety.laws import limit_norm, master_safe_force
from dualtele.topology import layout

(P_WFE, P_WFO, P_WXS, P_WXO, P_M, P_B, P_K, P_FLIM, P_TS, P_BETA, P_SENSOR, P_DAMP, P_TRUTH, P_CLOSED,
 P_OBS_EXT, P_OBS_B1) = range(16)
P_OBS_A, P_OBS_K = 16, 32
N_P = 40
S_X, S_DIFF, S_RPREV = 0, 8, 8 + N_DIFF
N_S = S_RPREV + 2
# the index table: where the tick's signals sit in the vector
ROW = ("t", "x_meas", "xd_meas", "acc", "a_model", "F_h_used", "x", "xd", "F_h", "F_h_sensor", "F_h_hat") + MASTER_TAIL
(I_T, I_XMEAS, I_XDMEAS, I_ACC, I_AMODEL, I_FHUSED, I_X, I_XD, I_FH, I_FHSENS, I_FHHAT, I_R, I_XDES, I_FCMD,
 I_SAT, I_SAFE, I_ENGAGE, I_RX_S_X, I_RX_S_FE, I_RX_O_X, I_RX_O_FH) = range(len(ROW) + 4)


@kernel
def master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    if p[P_CLOSED] > 0.0:
        rr_terms(coef, obs[OBS_Q:OBS_Q + 2], obs[OBS_QD:OBS_QD + 2], tm)
    x0, x1, v0, v1 = obs[OBS_X], obs[OBS_X + 1], obs[OBS_XD], obs[OBS_XD + 1]
    fe, fo = ix[I_RX_S_FE], ix[I_RX_O_FH]
    r0 = p[P_WFE] * row[fe] + p[P_WFO] * row[fo]                       # eqs. 10-11
    r1 = p[P_WFE] * row[fe + 1] + p[P_WFO] * row[fo + 1]
    X = s[S_X:S_X + 8]
    if p[P_OBS_EXT] == 0.0:                                            # eqs. 43-49, steady gain
        observer_update(X, p[P_OBS_A:P_OBS_A + 16], p[P_OBS_B1], p[P_OBS_K:P_OBS_K + 8],
                        -s[S_RPREV], -s[S_RPREV + 1], x0, x1, v0, v1)
    if p[P_SENSOR] > 0.0:
        fu0, fu1 = obs[OBS_F], obs[OBS_F + 1]
    else:
        fu0, fu1 = X[6], X[7]
    d = s[S_DIFF:S_DIFF + N_DIFF]
    diff_update(d, v0, v1, p[P_TS], p[P_BETA])
    ra0, ra1 = (g * r0, g * r1) if g < 1.0 else (r0, r1)               # safe mode: r ramps to zero
    am0, am1, fc0, fc1, saturated = master_law(p[P_M], p[P_B], p[P_K], p[P_FLIM], tm, x0, x1, v0, v1,
                                               fu0, fu1, ra0, ra1)     # eqs. 12-13
    if g < 1.0:                                                        # ... and damping fades in
        fc0 = master_safe_force(fc0, v0, g, p[P_DAMP])
        fc1 = master_safe_force(fc1, v1, g, p[P_DAMP])
        fc0, fc1, sat2 = limit_norm(fc0, fc1, p[P_FLIM])
        saturated = saturated or sat2
    s[S_RPREV], s[S_RPREV + 1] = ra0, ra1
    xs, xo = ix[I_RX_S_X], ix[I_RX_O_X]
    has = p[P_TRUTH] > 0.0
    row[ix[I_T]] = t
    write_sensed(row, obs, tr, has, ix[I_XMEAS], ix[I_XDMEAS], ix[I_X], ix[I_XD], ix[I_FH], ix[I_FHSENS])
    for a in range(2):
        row[ix[I_ACC] + a] = d[D_A + a]
        row[ix[I_AMODEL] + a] = am0 if a == 0 else am1
        row[ix[I_FHUSED] + a] = fu0 if a == 0 else fu1
        row[ix[I_FHHAT] + a] = X[6 + a]
    write_master_tail(row, ix, I_R, xs, xo, p[P_WXS], p[P_WXO], r0, r1, fc0, fc1, saturated, safe, g)


class MasterNode:
    """The compiled tick wired to a device; the runtime owns the clock, the bus and the records."""

    def __init__(self, cfg: Experiment, name: str, device: MasterDevice):
        if name not in ("m1", "m2"):
            raise ValueError(name)
        self.name = name
        self.other = "m2" if name == "m1" else "m1"
        self.layout = layout(name)
        mc = getattr(cfg, name)
        self.alpha = cfg.alpha
        self.Ts = cfg.timing.Ts
        self.device = device
        self.arm, coef = arm_terms(mc.device)
        self.closed = coef is not None            # closed-form terms, else Pinocchio's
        self.coef = coef if coef is not None else np.zeros(1)
        self.params = MasterParams.from_config(mc.impedance, mc.force_limit)
        imp = mc.impedance
        self.obs_model = make_observer(imp.M, imp.B, imp.K, +1.0, self.Ts, mc.observer)
        self._recursive = initial_state(self.obs_model).P     # covariances (recursive filter), else None
        self.beta = lowpass_coefficient(mc.noise.acc_cutoff, self.Ts)
        p = np.zeros(N_P)
        p[P_WFE], p[P_WFO] = reflected_weights(cfg.alpha, name)
        p[P_WXS], p[P_WXO] = (cfg.alpha, 1.0 - cfg.alpha) if name == "m1" else (1.0 - cfg.alpha, cfg.alpha)
        p[P_M], p[P_B], p[P_K], p[P_FLIM] = imp.M, imp.B, imp.K, mc.force_limit
        p[P_TS], p[P_BETA], p[P_SENSOR] = self.Ts, self.beta, mc.force_source == "sensor"
        p[P_DAMP], p[P_TRUTH], p[P_CLOSED] = cfg.safety.master_damping, device.truth() is not None, coef is not None
        p[P_OBS_EXT] = self._recursive is not None
        pack_observer(p, self.obs_model, P_OBS_A, P_OBS_K, P_OBS_B1)
        self.P = p
        self.S = np.zeros(N_S)
        self.T = np.zeros(N_TERMS)
        lay = self.layout
        self.ix = index_table(lay, ROW, [lay.rx["slave"].signals["x_meas"], lay.rx["slave"].signals["F_e_used"],
                                         lay.rx[self.other].signals["x_meas"], lay.rx[self.other].signals["F_h_used"]])
        self.f_cmd = lay["F_cmd"]
        self.guard = SafetyGuard(cfg.safety, name, ("slave", self.other), self.Ts)
        self._dummy_truth = np.zeros(8)

    def warm_up(self, row: np.ndarray) -> None:
        warm_tick(self, master_tick, self.device, row)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        """One tick: `row` is the node's signal vector (received blocks already current), g the
        law's weight; `entered_safe` is the slave's cue to hold (a master holds nothing)."""
        obs, tr = sense(self, self.device, S_X, -self.S[S_RPREV:S_RPREV + 2])   # input: last tick's -r
        master_tick(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe)
        self.device.command_force(stop_fade(self.guard, row, self.f_cmd))
