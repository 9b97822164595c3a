"""The baseline schemes' nodes (docs/schemes.md): what every baseline master and slave do
around their channels, and the node objects that run a baseline's compiled tick.

A baseline master renders a force opposing the hand (its channels' forces) on the device;
the slave tracks a reference with the Cartesian PD of control/baseline.py. Around that, the
same as the paper's nodes: the arm's terms, a Kalman force observer (eqs. 43-49; the model is
the device's own apparent mass at home with the command as input, there being no rendered
impedance), the force source, the safe-mode blend (the master's force ramps out and damping
fades in; the slave holds its position by computed torque) and the limits. Both record the
paper's objectives as they saw them (x_des, r; x_sd, F_ed, e, ed), so that every scheme is
measured the same way (io/metrics.py).

A scheme is a `Law`: its tick kernel, the extra own signals it writes, the received signals
it reads and its parameters, packed after the shared ones (`P_LAW`, state from `S_LAW`, index
table entries from `I_LAW`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from dualtele.control.baseline import device_force, pd_torque
from dualtele.control.computed_torque import computed_torque
from dualtele.control.master import reflected_weights
from dualtele.devices.interfaces import OBS_F, OBS_Q, OBS_QD, OBS_X, OBS_XD
from dualtele.devices.rr import N_TERMS, rr_terms
from dualtele.devices.sim import arm_terms
from dualtele.estimation.kalman import initial_state, make_observer, observer_update
from dualtele.jit import kernel
from dualtele.nodes.common import (MASTER_TAIL, index_table, pack_observer, sense, stop_fade, warm_tick,
                                   write_master_tail, write_sensed)
from dualtele.safety import SafetyGuard
from dualtele.safety.laws import blend, limit_max, slave_hold_acceleration
from dualtele.topology import layout

N_LAW = 12                 # room for a law's own parameters
# master: parameters, state, index table
(P_WFE, P_WFO, P_WXS, P_WXO, P_FLIM, P_TS, P_SENSOR, P_DAMP, P_TRUTH, P_CLOSED, P_OBS_EXT, P_OBS_B1) = range(12)
P_OBS_A, P_OBS_K, P_LAW = 12, 28, 36
N_P = P_LAW + N_LAW
S_X, S_UPREV, S_LAW = 0, 8, 10
N_S = S_LAW + 16
MASTER_ROW = ("t", "x_meas", "xd_meas", "F_h_used", "x", "xd", "F_h", "F_h_sensor", "F_h_hat") + MASTER_TAIL
(I_T, I_XMEAS, I_XDMEAS, I_FHUSED, I_X, I_XD, I_FH, I_FHSENS, I_FHHAT, I_R, I_XDES, I_FCMD, I_SAT, I_SAFE,
 I_ENGAGE, I_RX_S_X, I_RX_S_FE, I_RX_O_X, I_RX_O_FH) = range(len(MASTER_ROW) + 4)
I_LAW = len(MASTER_ROW) + 4
# slave
(Q_AL, Q_TS, Q_TLIM, Q_SENSOR, Q_MNOM, Q_KHOLD, Q_BHOLD, Q_TRUTH, Q_CLOSED, Q_OBS_EXT, Q_OBS_B1, Q_K, Q_B) = range(13)
Q_OBS_A, Q_OBS_K, Q_LAW = 13, 29, 37
N_Q = Q_LAW + N_LAW
T_X, T_UPREV, T_HOLD, T_LAW = 0, 8, 10, 12
N_T = T_LAW + 16
SLAVE_ROW = ("t", "x_meas", "xd_meas", "F_e_used", "x", "xd", "F_e", "F_e_sensor", "F_e_hat", "x_sd", "x_ref", "e",
             "ed", "F_ed", "F_s", "tau", "saturated", "safe", "engage")
(J_T, J_XMEAS, J_XDMEAS, J_FEUSED, J_X, J_XD, J_FE, J_FESENS, J_FEHAT, J_XSD, J_XREF, J_E, J_ED, J_FED, J_FS, J_TAU,
 J_SAT, J_SAFE, J_ENGAGE) = range(len(SLAVE_ROW))
SLAVE_RX = ("x_meas", "xd_meas", "F_h_used")           # of each master's message
J_M1, J_M2 = len(SLAVE_ROW), len(SLAVE_ROW) + len(SLAVE_RX)
R_X, R_XD, R_FH = range(len(SLAVE_RX))
J_LAW = len(SLAVE_ROW) + 2 * len(SLAVE_RX)


@kernel
def force_used(p, X, a_at, k_at, b1_at, ext, sensor, u0, u1, obs):
    """The steady-gain observer step on X (eqs. 43-49; input u, last tick's command) unless the
    recursive filter runs outside the kernel (ext), then the force the law uses: the sensor's
    or the estimate."""
    if ext == 0.0:
        observer_update(X, p[a_at:a_at + 16], p[b1_at], p[k_at:k_at + 8], u0, u1,
                        obs[OBS_X], obs[OBS_X + 1], obs[OBS_XD], obs[OBS_XD + 1])
    if sensor > 0.0:
        return obs[OBS_F], obs[OBS_F + 1]
    return X[6], X[7]


@kernel
def master_begin(p, s, coef, tm, obs):
    """Arm terms, the observer step (input: last tick's command) -> the hand force used."""
    if p[P_CLOSED] > 0.0:
        rr_terms(coef, obs[OBS_Q:OBS_Q + 2], obs[OBS_QD:OBS_QD + 2], tm)
    return force_used(p, s[S_X:S_X + 8], P_OBS_A, P_OBS_K, P_OBS_B1, p[P_OBS_EXT], p[P_SENSOR],
                      s[S_UPREV], s[S_UPREV + 1], obs)


@kernel
def desired_hand_force(p, ix, row):
    """r_i of eqs. 10-11 from the latest received forces (the desired hand force, eqs. 7-8)."""
    fe, fo = ix[I_RX_S_FE], ix[I_RX_O_FH]
    return (p[P_WFE] * row[fe] + p[P_WFO] * row[fo],                  # eqs. 10-11
            p[P_WFE] * row[fe + 1] + p[P_WFO] * row[fo + 1])


@kernel
def master_end(p, s, ix, obs, tr, row, t, g, safe, f0, f1, gf, r0, r1, fu0, fu1):
    """Command the force (f0, f1) opposing the hand, weighted by gf (control/baseline.py
    `device_force`); write the common signals -> the limit's scale."""
    fc0, fc1, k, saturated = device_force(f0, f1, obs[OBS_XD], obs[OBS_XD + 1], gf, g, p[P_DAMP], p[P_FLIM])
    s[S_UPREV], s[S_UPREV + 1] = fc0, fc1
    xs, xo = ix[I_RX_S_X], ix[I_RX_O_X]
    has = p[P_TRUTH] > 0.0
    row[ix[I_T]] = t
    write_sensed(row, obs, tr, has, ix[I_XMEAS], ix[I_XDMEAS], ix[I_X], ix[I_XD], ix[I_FH], ix[I_FHSENS])
    for a in range(2):
        row[ix[I_FHUSED] + a] = fu0 if a == 0 else fu1
        row[ix[I_FHHAT] + a] = s[S_X + 6 + a]
    write_master_tail(row, ix, I_R, xs, xo, p[P_WXS], p[P_WXO], r0, r1, fc0, fc1, saturated, safe, g)
    return k


@kernel
def slave_begin(p, s, coef, tm, obs, hold_now):
    """Arm terms, the hold point, the observer step -> the environment force used."""
    if p[Q_CLOSED] > 0.0:
        rr_terms(coef, obs[OBS_Q:OBS_Q + 2], obs[OBS_QD:OBS_QD + 2], tm)
    if hold_now:                                       # went safe now (or the first tick): hold here
        s[T_HOLD], s[T_HOLD + 1] = obs[OBS_X], obs[OBS_X + 1]
    return force_used(p, s[T_X:T_X + 8], Q_OBS_A, Q_OBS_K, Q_OBS_B1, p[Q_OBS_EXT], p[Q_SENSOR],
                      s[T_UPREV], s[T_UPREV + 1], obs)


@kernel
def slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xr0, xr1, fs0, fs1, fu0, fu1):
    """Apply the PD force (fs0, fs1) (tau = J^T F_s + h, blended with the hold while safe,
    limited); write the common signals, the paper's objectives among them."""
    t0, t1 = pd_torque(tm, fs0, fs1)
    u0, u1 = fs0, fs1
    if g < 1.0:                                        # safe mode: hold the position (as the paper's slave)
        a0 = slave_hold_acceleration(obs[OBS_X], obs[OBS_XD], s[T_HOLD], p[Q_KHOLD], p[Q_BHOLD])
        a1 = slave_hold_acceleration(obs[OBS_X + 1], obs[OBS_XD + 1], s[T_HOLD + 1], p[Q_KHOLD], p[Q_BHOLD])
        h0, h1 = computed_torque(tm, a0, a1, fu0, fu1)
        t0, t1 = blend(g, t0, h0), blend(g, t1, h1)
        u0 = blend(g, fs0, p[Q_MNOM] * a0 + fu0)
        u1 = blend(g, fs1, p[Q_MNOM] * a1 + fu1)
    t0, t1, saturated = limit_max(t0, t1, p[Q_TLIM])
    s[T_UPREV], s[T_UPREV + 1] = u0, u1
    al = p[Q_AL]
    has = p[Q_TRUTH] > 0.0
    row[ix[J_T]] = t
    write_sensed(row, obs, tr, has, ix[J_XMEAS], ix[J_XDMEAS], ix[J_X], ix[J_XD], ix[J_FE], ix[J_FESENS])
    for a in range(2):
        x_sd = al * row[ix[J_M1 + R_X] + a] + (1.0 - al) * row[ix[J_M2 + R_X] + a]           # eq. 4
        v_sd = al * row[ix[J_M1 + R_XD] + a] + (1.0 - al) * row[ix[J_M2 + R_XD] + a]
        row[ix[J_FEUSED] + a] = fu0 if a == 0 else fu1
        row[ix[J_FEHAT] + a] = s[T_X + 6 + a]
        row[ix[J_XSD] + a] = x_sd
        row[ix[J_XREF] + a] = xr0 if a == 0 else xr1
        row[ix[J_E] + a] = obs[OBS_X + a] - x_sd                                              # eq. 16
        row[ix[J_ED] + a] = obs[OBS_XD + a] - v_sd                                            # eq. 17
        row[ix[J_FED] + a] = al * row[ix[J_M1 + R_FH] + a] + (1.0 - al) * row[ix[J_M2 + R_FH] + a]   # eq. 9
        row[ix[J_FS] + a] = fs0 if a == 0 else fs1
    row[ix[J_TAU]], row[ix[J_TAU] + 1] = t0, t1
    row[ix[J_SAT]] = 1.0 if saturated else 0.0
    row[ix[J_SAFE]] = 1.0 if safe else 0.0
    row[ix[J_ENGAGE]] = g


@dataclass(frozen=True)
class Law:
    """A baseline scheme's side of one role: its tick kernel, the own signals it writes beyond
    the common ones, the received signals it reads (peer, signal; `{me}` is the reading
    node's name, `other` a master's other master; `seq`: that peer's sequence-number column)
    and its parameters (cfg, node) -> values."""
    tick: Callable
    row: tuple[str, ...] = ()
    rx: tuple[tuple[str, str], ...] = ()
    params: Callable | None = None


def _law_tables(lay, name: str, law: Law, common_row, common_rx) -> np.ndarray:
    other = {"m1": "m2", "m2": "m1"}.get(name, "")
    rx = []
    for peer, sig in law.rx:
        got = lay.rx[other if peer == "other" else peer]
        rx.append(got.seq if sig == "seq" else got.signals[sig.format(me=name)])
    return index_table(lay, common_row, common_rx + [lay[n] for n in law.row] + rx)     # the I_/J_ order


def _pack_law(p: np.ndarray, at: int, law: Law, cfg, name: str) -> None:
    if law.params is not None:
        vals = np.asarray(law.params(cfg, name), dtype=float)
        if len(vals) > N_LAW:
            raise ValueError(f"a law has at most {N_LAW} parameters")
        p[at:at + len(vals)] = vals


class BaselineMaster:
    """A baseline master: the device, its observer and safety, and the law's compiled tick."""

    def __init__(self, cfg, name: str, device, law: Law):
        if name not in ("m1", "m2"):
            raise ValueError(name)
        self.name, self.other, self.law = name, ("m2" if name == "m1" else "m1"), law
        self.layout = lay = layout(name, cfg.scheme)
        mc = getattr(cfg, name)
        self.alpha, self.Ts, self.device = cfg.alpha, cfg.timing.Ts, device
        self.arm, coef = arm_terms(mc.device)
        self.closed = coef is not None
        self.coef = coef if coef is not None else np.zeros(1)
        self.m_dev = float(np.mean(np.diag(self.arm.task_inertia(self.arm.q_home))))
        self.obs_model = make_observer(self.m_dev, 0.0, 0.0, +1.0, self.Ts, mc.observer)
        self._recursive = initial_state(self.obs_model).P
        p = np.zeros(N_P)
        p[P_WFE], p[P_WFO] = reflected_weights(cfg.alpha, name)
        p[P_WXS], p[P_WXO] = (cfg.alpha, 1.0 - cfg.alpha) if name == "m1" else (1.0 - cfg.alpha, cfg.alpha)
        p[P_FLIM], p[P_TS], p[P_SENSOR] = mc.force_limit, self.Ts, mc.force_source == "sensor"
        p[P_DAMP], p[P_TRUTH], p[P_CLOSED] = cfg.safety.master_damping, device.truth() is not None, self.closed
        p[P_OBS_EXT] = self._recursive is not None
        pack_observer(p, self.obs_model, P_OBS_A, P_OBS_K, P_OBS_B1)
        _pack_law(p, P_LAW, law, cfg, name)
        self.P, self.S, self.T = p, np.zeros(N_S), np.zeros(N_TERMS)
        self.ix = _law_tables(lay, name, law, MASTER_ROW,
                              [lay.rx["slave"].signals["x_meas"], lay.rx["slave"].signals["F_e_used"],
                               lay.rx[self.other].signals["x_meas"], lay.rx[self.other].signals["F_h_used"]])
        self.f_cmd = lay["F_cmd"]
        self.guard = SafetyGuard(cfg.safety, name, ("slave", self.other), self.Ts)
        self._dummy_truth = np.zeros(8)

    def warm_up(self, row: np.ndarray) -> None:
        warm_tick(self, self.law.tick, self.device, row)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        obs, tr = sense(self, self.device, S_X, self.S[S_UPREV:S_UPREV + 2])
        self.law.tick(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe)
        self.device.command_force(stop_fade(self.guard, row, self.f_cmd))


class BaselineSlave:
    """A baseline slave: the robot, its observer and safety, and the law's compiled tick."""

    def __init__(self, cfg, robot, law: Law):
        self.name, self.law = "slave", law
        sc = cfg.slave
        self.layout = lay = layout("slave", cfg.scheme)
        self.robot, self.alpha, self.Ts = robot, cfg.alpha, cfg.timing.Ts
        self.arm, coef = arm_terms(sc.arm)
        self.closed = coef is not None
        self.coef = coef if coef is not None else np.zeros(1)
        self.m_nom = float(np.mean(np.diag(self.arm.task_inertia(self.arm.q_home))))
        self.obs_model = make_observer(self.m_nom, 0.0, 0.0, -1.0, self.Ts, sc.observer)
        self._recursive = initial_state(self.obs_model).P
        pd = cfg.schemes.slave_pd
        p = np.zeros(N_Q)
        p[Q_AL], p[Q_TS], p[Q_TLIM], p[Q_SENSOR] = cfg.alpha, self.Ts, sc.torque_limit, sc.force_source == "sensor"
        p[Q_MNOM], p[Q_KHOLD], p[Q_BHOLD] = self.m_nom, cfg.safety.hold_stiffness, cfg.safety.hold_damping
        p[Q_TRUTH], p[Q_CLOSED], p[Q_OBS_EXT] = robot.truth() is not None, self.closed, self._recursive is not None
        p[Q_K], p[Q_B] = pd.K, pd.B
        pack_observer(p, self.obs_model, Q_OBS_A, Q_OBS_K, Q_OBS_B1)
        _pack_law(p, Q_LAW, law, cfg, "slave")
        self.P, self.S, self.T = p, np.zeros(N_T), np.zeros(N_TERMS)
        self.ix = _law_tables(lay, "slave", law, SLAVE_ROW, [lay.rx[m].signals[n] for m in ("m1", "m2") for n in SLAVE_RX])
        self.tau = lay["tau"]
        self.guard = SafetyGuard(cfg.safety, "slave", ("m1", "m2"), self.Ts)
        self._started = False
        self._dummy_truth = np.zeros(8)

    def warm_up(self, row: np.ndarray) -> None:
        warm_tick(self, self.law.tick, self.robot, row, True)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        obs, tr = sense(self, self.robot, T_X, self.S[T_UPREV:T_UPREV + 2])
        hold_now = entered_safe or not self._started
        self._started = True
        self.law.tick(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe,
                      hold_now)
        self.robot.command_torque(stop_fade(self.guard, row, self.tau))
