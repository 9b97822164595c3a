"""Slave node: read the robot and the inbox, run the sliding-mode controller (and optionally
the environment-force observer), command the robot, publish the state."""

from __future__ import annotations

import numpy as np

from dualtele.config import Experiment
from dualtele.control.slave import Reference, SlaveCtlState, SlaveParams, slave_step
from dualtele.devices.arm import ArmModel
from dualtele.devices.interfaces import SlaveRobot
from dualtele.estimation.kalman import initial_state, make_observer, observer_step
from dualtele.io.timeseries import Columns
from dualtele.messages.types import MasterState, SlaveState
from dualtele.control.computed_torque import computed_torque
from dualtele.safety import SafetyGuard
from dualtele.safety.laws import blend, limit_max, slave_hold_acceleration

Z2 = np.zeros(2)
J12 = ("1", "2")

SLAVE_COLUMNS = Columns.build([
    ("t", 1, "s"),
    ("x", 2, "m"), ("xd", 2, "m/s"),
    ("x_meas", 2, "m"), ("xd_meas", 2, "m/s"),
    ("F_e", 2, "N"), ("F_e_sensor", 2, "N"), ("F_e_hat", 2, "N"), ("F_e_used", 2, "N"),
    ("rx_x_m1", 2, "m"), ("rx_xd_m1", 2, "m/s"), ("rx_A_m1", 2, "m/s^2"),
    ("rx_x_m2", 2, "m"), ("rx_xd_m2", 2, "m/s"), ("rx_A_m2", 2, "m/s^2"),
    ("rx_F_h1", 2, "N"), ("rx_F_h2", 2, "N"),
    ("x_sd", 2, "m"),                      # eq. 4 as the slave saw it
    ("e", 2, "m"), ("ed", 2, "m/s"), ("S", 2, "m/s"), ("a_s", 2, "m/s^2"),
    ("F_ed", 2, "N"),                      # eq. 9 as the slave saw it
    ("tau", 2, "N m"), ("saturated", 1, "-"),
    ("rx_seq_m1", 1, "-"), ("rx_seq_m2", 1, "-"),
    ("safe", 1, "-"), ("engage", 1, "-"),  # safe mode (1) and the law's weight g (safety/)
], suffixes={"tau": J12})


class SlaveNode:
    def __init__(self, cfg: Experiment, robot: SlaveRobot):
        self.name = "slave"
        sc = cfg.slave
        self.robot = robot
        self.alpha = cfg.alpha
        self.Ts = cfg.timing.Ts
        self.arm = ArmModel(sc.arm)
        self.params = SlaveParams.from_config(sc, cfg.alpha, self.Ts)
        self.ctl = SlaveCtlState.zero()
        self.use_measured_acc = sc.feedforward == "measured"
        # environment-force observer: nominal tip mass = mean apparent mass at home
        self.m_nom = float(np.mean(np.diag(self.arm.task_inertia(self.arm.q_home))))
        self.obs_model = make_observer(self.m_nom, 0.0, 0.0, -1.0, self.Ts, sc.observer)
        self.obs_state = initial_state(self.obs_model)
        self.use_sensor = sc.force_source == "sensor"
        self.u_prev = Z2
        self.seq = 0
        self.columns = SLAVE_COLUMNS
        self.guard = SafetyGuard(cfg.safety, "slave", ("m1", "m2"), self.Ts)
        self.hold_gains = (cfg.safety.hold_stiffness, cfg.safety.hold_damping)
        self.x_hold: np.ndarray | None = None      # where the slave holds while safe

    def tick(self, t_ns: int, peers: dict, row: np.ndarray | None, links: dict | None = None) -> SlaveState:
        """links: per peer (last arrival, last release) [ns] for the watchdog (Inbox.links())."""
        was_safe = self.guard.safe
        g = self.guard.update(t_ns, links) if links is not None else self.guard.engage.step(False)
        obs = self.robot.observe()
        if self.x_hold is None or (self.guard.safe and not was_safe):
            self.x_hold = obs.x.copy()
        terms = self.arm.terms(obs.q, obs.qd)
        m1: MasterState | None = peers.get("m1")
        m2: MasterState | None = peers.get("m2")
        ref = Reference(*_master_ref(m1, self.use_measured_acc), *_master_ref(m2, self.use_measured_acc))
        self.obs_state = observer_step(self.obs_model, self.obs_state, self.u_prev, obs.x, obs.xd)
        f_hat = self.obs_state.force
        f_used = obs.force if self.use_sensor else f_hat
        out, ctl = slave_step(self.params, self.ctl, terms, obs.x, obs.xd, f_used, ref)
        if not self.guard.safe:          # the sliding integrals are frozen while safe
            self.ctl = ctl
        tau, a_cmd, saturated = out.tau, out.a_s, out.saturated
        if g < 1.0:                      # safe mode: hold the position with damping (blended by g)
            a_cmd = blend(g, out.a_s, slave_hold_acceleration(obs.x, obs.xd, self.x_hold, *self.hold_gains))
            tau, saturated = limit_max(computed_torque(terms, a_cmd, f_used), self.params.torque_limit)
        self.guard.limited += bool(saturated)
        self.robot.command_torque(tau)
        self.u_prev = self.m_nom * a_cmd + f_used
        self.seq += 1
        msg = SlaveState("slave", self.seq, t_ns, obs.x, obs.xd, f_used.copy())
        if row is not None:
            c = self.columns.slices
            tr = self.robot.truth()
            f_h1 = m1.f_h if m1 is not None else Z2
            f_h2 = m2.f_h if m2 is not None else Z2
            row[c["t"]] = t_ns * 1e-9
            row[c["x"]] = tr.x if tr is not None else obs.x
            row[c["xd"]] = tr.xd if tr is not None else obs.xd
            row[c["x_meas"]] = obs.x
            row[c["xd_meas"]] = obs.xd
            row[c["F_e"]] = tr.force if tr is not None else obs.force
            row[c["F_e_sensor"]] = obs.force
            row[c["F_e_hat"]] = f_hat
            row[c["F_e_used"]] = f_used
            row[c["rx_x_m1"]] = ref.x_m1
            row[c["rx_xd_m1"]] = ref.xd_m1
            row[c["rx_A_m1"]] = ref.A_m1
            row[c["rx_x_m2"]] = ref.x_m2
            row[c["rx_xd_m2"]] = ref.xd_m2
            row[c["rx_A_m2"]] = ref.A_m2
            row[c["rx_F_h1"]] = f_h1
            row[c["rx_F_h2"]] = f_h2
            row[c["x_sd"]] = out.x_sd
            row[c["e"]] = out.e
            row[c["ed"]] = out.ed
            row[c["S"]] = out.S
            row[c["a_s"]] = out.a_s
            row[c["F_ed"]] = self.alpha * f_h1 + (1 - self.alpha) * f_h2
            row[c["tau"]] = tau
            row[c["saturated"]] = saturated
            row[c["rx_seq_m1"]] = m1.seq if m1 is not None else 0
            row[c["rx_seq_m2"]] = m2.seq if m2 is not None else 0
            row[c["safe"]] = self.guard.safe
            row[c["engage"]] = g
        return msg


def _master_ref(m: MasterState | None, measured: bool):
    if m is None:
        return Z2, Z2, Z2
    return m.x, m.xd, (m.acc if measured else m.a_model)
