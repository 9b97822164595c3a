"""Slave node: one compiled tick over the node's signal vector — arm terms, the
environment-force observer, the sliding-mode law, the safe-mode hold — and the robot read
and commanded around it."""

from __future__ import annotations

import numpy as np

from dualtele.config import Experiment
from dualtele.control.computed_torque import computed_torque
from dualtele.control.slave import SlaveParams, slave_axis
from dualtele.devices.interfaces import OBS_F, OBS_Q, OBS_QD, OBS_X, OBS_XD, SlaveRobot
from dualtele.devices.rr import N_TERMS, rr_terms
from dualtele.devices.sim import arm_terms
from dualtele.estimation.kalman import initial_state, make_observer, observer_update
from dualtele.jit import kernel
from dualtele.nodes.common import index_table, pack_observer, sense, stop_fade, warm_tick, write_sensed
from dualtele.safety import SafetyGuard
from dualtele.safety.laws import blend, limit_max, slave_hold_acceleration
from dualtele.topology import layout

(P_AL, P_M, P_B, P_K, P_KSLID, P_PHI, P_TS, P_TLIM, P_SENSOR, P_MNOM, P_KHOLD, P_BHOLD, P_TRUTH, P_CLOSED,
 P_OBS_EXT, P_OBS_B1, P_MODEL_FF) = range(17)
P_OBS_A, P_OBS_K = 17, 33
N_P = 41
S_X, S_INT_E, S_INT_FE, S_UPREV, S_HOLD = 0, 8, 10, 12, 14
N_S = 16
ROW = ("t", "x_meas", "xd_meas", "F_e_used", "x", "xd", "F_e", "F_e_sensor", "F_e_hat", "x_sd", "e", "ed", "S",
       "a_s", "F_ed", "tau", "saturated", "safe", "engage")
RX = ("x_meas", "xd_meas", "acc", "a_model", "F_h_used")      # what the slave uses of each master's message
(I_T, I_XMEAS, I_XDMEAS, I_FEUSED, I_X, I_XD, I_FE, I_FESENS, I_FEHAT, I_XSD, I_E, I_ED, I_S, I_AS, I_FED, I_TAU,
 I_SAT, I_SAFE, I_ENGAGE) = range(len(ROW))
I_M1, I_M2 = len(ROW), len(ROW) + len(RX)              # then per master: x, xd, acc, a_model, F_h
R_X, R_XD, R_ACC, R_AMODEL, R_FH = range(len(RX))


@kernel
def slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    if p[P_CLOSED] > 0.0:
        rr_terms(coef, obs[OBS_Q:OBS_Q + 2], obs[OBS_QD:OBS_QD + 2], tm)
    if hold_now:                                       # went safe now (or the first tick): hold here
        s[S_HOLD], s[S_HOLD + 1] = obs[OBS_X], obs[OBS_X + 1]
    x0, x1, v0, v1 = obs[OBS_X], obs[OBS_X + 1], obs[OBS_XD], obs[OBS_XD + 1]
    X = s[S_X:S_X + 8]
    if p[P_OBS_EXT] == 0.0:
        observer_update(X, p[P_OBS_A:P_OBS_A + 16], p[P_OBS_B1], p[P_OBS_K:P_OBS_K + 8],
                        s[S_UPREV], s[S_UPREV + 1], x0, x1, v0, v1)
    if p[P_SENSOR] > 0.0:
        fu0, fu1 = obs[OBS_F], obs[OBS_F + 1]
    else:
        fu0, fu1 = X[6], X[7]
    acc = R_AMODEL if p[P_MODEL_FF] > 0.0 else R_ACC   # the master acceleration fed forward
    x_1, xd_1, A_1 = ix[I_M1 + R_X], ix[I_M1 + R_XD], ix[I_M1 + acc]
    x_2, xd_2, A_2 = ix[I_M2 + R_X], ix[I_M2 + R_XD], ix[I_M2 + acc]
    xsd0, e0, ed0, S0, as0, ie0, if0 = slave_axis(
        p[P_AL], p[P_M], p[P_B], p[P_K], p[P_KSLID], p[P_PHI], p[P_TS], x0, v0, fu0,
        row[x_1], row[xd_1], row[A_1], row[x_2], row[xd_2], row[A_2], s[S_INT_E], s[S_INT_FE])
    xsd1, e1, ed1, S1, as1, ie1, if1 = slave_axis(
        p[P_AL], p[P_M], p[P_B], p[P_K], p[P_KSLID], p[P_PHI], p[P_TS], x1, v1, fu1,
        row[x_1 + 1], row[xd_1 + 1], row[A_1 + 1], row[x_2 + 1], row[xd_2 + 1], row[A_2 + 1],
        s[S_INT_E + 1], s[S_INT_FE + 1])
    if not safe:                                       # the sliding integrals are frozen while safe
        s[S_INT_E], s[S_INT_E + 1], s[S_INT_FE], s[S_INT_FE + 1] = ie0, ie1, if0, if1
    t0, t1 = computed_torque(tm, as0, as1, fu0, fu1)   # eq. 21
    t0, t1, saturated = limit_max(t0, t1, p[P_TLIM])
    ac0, ac1 = as0, as1
    if g < 1.0:                                        # safe mode: hold the position with damping (blended by g)
        ac0 = blend(g, as0, slave_hold_acceleration(x0, v0, s[S_HOLD], p[P_KHOLD], p[P_BHOLD]))
        ac1 = blend(g, as1, slave_hold_acceleration(x1, v1, s[S_HOLD + 1], p[P_KHOLD], p[P_BHOLD]))
        t0, t1 = computed_torque(tm, ac0, ac1, fu0, fu1)
        t0, t1, saturated = limit_max(t0, t1, p[P_TLIM])
    s[S_UPREV] = p[P_MNOM] * ac0 + fu0
    s[S_UPREV + 1] = p[P_MNOM] * ac1 + fu1
    has = p[P_TRUTH] > 0.0
    al = p[P_AL]
    row[ix[I_T]] = t
    write_sensed(row, obs, tr, has, ix[I_XMEAS], ix[I_XDMEAS], ix[I_X], ix[I_XD], ix[I_FE], ix[I_FESENS])
    for a in range(2):
        row[ix[I_FEUSED] + a] = fu0 if a == 0 else fu1
        row[ix[I_FEHAT] + a] = X[6 + a]
        row[ix[I_FED] + a] = al * row[ix[I_M1 + R_FH] + a] + (1.0 - al) * row[ix[I_M2 + R_FH] + a]     # eq. 9
    for i, v in ((I_XSD, xsd0), (I_E, e0), (I_ED, ed0), (I_S, S0), (I_AS, as0)):
        row[ix[i]] = v
    for i, v in ((I_XSD, xsd1), (I_E, e1), (I_ED, ed1), (I_S, S1), (I_AS, as1)):
        row[ix[i] + 1] = v
    row[ix[I_TAU]], row[ix[I_TAU] + 1] = t0, t1
    row[ix[I_SAT]] = 1.0 if saturated else 0.0
    row[ix[I_SAFE]] = 1.0 if safe else 0.0
    row[ix[I_ENGAGE]] = g


class SlaveNode:
    def __init__(self, cfg: Experiment, robot: SlaveRobot):
        self.name = "slave"
        sc = cfg.slave
        self.layout = lay = layout("slave")
        self.robot = robot
        self.alpha = cfg.alpha
        self.Ts = cfg.timing.Ts
        self.arm, coef = arm_terms(sc.arm)
        self.closed = coef is not None            # closed-form terms, else Pinocchio's
        self.coef = coef if coef is not None else np.zeros(1)
        self.params = SlaveParams.from_config(sc, cfg.alpha, self.Ts)
        # environment-force observer: nominal tip mass = mean apparent mass at home
        self.m_nom = float(np.mean(np.diag(self.arm.task_inertia(self.arm.q_home))))
        self.obs_model = make_observer(self.m_nom, 0.0, 0.0, -1.0, self.Ts, sc.observer)
        self._recursive = initial_state(self.obs_model).P
        pr = self.params
        p = np.zeros(N_P)
        p[P_AL], p[P_M], p[P_B], p[P_K], p[P_KSLID], p[P_PHI] = pr.alpha, pr.M, pr.B, pr.K, pr.K_slid, pr.phi
        p[P_TS], p[P_TLIM], p[P_SENSOR], p[P_MNOM] = pr.Ts, pr.torque_limit, sc.force_source == "sensor", self.m_nom
        p[P_KHOLD], p[P_BHOLD] = cfg.safety.hold_stiffness, cfg.safety.hold_damping
        p[P_TRUTH], p[P_CLOSED] = robot.truth() is not None, coef is not None
        p[P_OBS_EXT], p[P_MODEL_FF] = self._recursive is not None, sc.feedforward == "model"
        pack_observer(p, self.obs_model, P_OBS_A, P_OBS_K, P_OBS_B1)
        self.P = p
        self.S = np.zeros(N_S)
        self.T = np.zeros(N_TERMS)
        self.ix = index_table(lay, ROW, [lay.rx[m].signals[n] for m in ("m1", "m2") for n in RX])
        self.tau = lay["tau"]
        self.guard = SafetyGuard(cfg.safety, "slave", ("m1", "m2"), self.Ts)
        self._started = False
        self._dummy_truth = np.zeros(8)

    def warm_up(self, row: np.ndarray) -> None:
        warm_tick(self, slave_tick, self.robot, row, True)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        obs, tr = sense(self, self.robot, S_X, self.S[S_UPREV:S_UPREV + 2])
        hold_now = entered_safe or not self._started
        self._started = True
        slave_tick(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe, hold_now)
        self.robot.command_torque(stop_fade(self.guard, row, self.tau))
