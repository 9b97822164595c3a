"""Master node: read the device and the inbox, run the observer and the controller, command
the device, publish the state. The same object runs in the lock-step runner and in a process.
"""

from __future__ import annotations

import numpy as np

from dualtele.config import Experiment
from dualtele.control.master import MasterParams, master_step, reflected_force
from dualtele.devices.arm import ArmModel
from dualtele.devices.interfaces import MasterDevice
from dualtele.estimation.differentiator import DiffState, diff_step, lowpass_coefficient
from dualtele.estimation.kalman import initial_state, make_observer, observer_step
from dualtele.io.timeseries import Columns
from dualtele.messages.types import MasterState, SlaveState
from dualtele.safety import SafetyGuard
from dualtele.safety.laws import limit_norm, master_safe_force

Z2 = np.zeros(2)

MASTER_COLUMNS = Columns.build([
    ("t", 1, "s"),
    ("x", 2, "m"), ("xd", 2, "m/s"),                      # true tip state (simulation) or measured
    ("x_meas", 2, "m"), ("xd_meas", 2, "m/s"),            # what the controller saw
    ("acc", 2, "m/s^2"), ("a_model", 2, "m/s^2"),         # measured and model accelerations
    ("F_h", 2, "N"),                                      # true hand force (simulation) or sensor
    ("F_h_sensor", 2, "N"), ("F_h_hat", 2, "N"), ("F_h_used", 2, "N"),
    ("r", 2, "N"),                                        # reflected force = F_hd (eqs. 7, 8)
    ("x_des", 2, "m"),                                    # x_md as this node saw it (eqs. 5, 6)
    ("rx_x_s", 2, "m"), ("rx_F_e", 2, "N"), ("rx_x_o", 2, "m"), ("rx_F_h_o", 2, "N"),
    ("F_cmd", 2, "N"), ("saturated", 1, "-"),
    ("rx_seq_s", 1, "-"), ("rx_seq_o", 1, "-"),
    ("safe", 1, "-"), ("engage", 1, "-"),                 # safe mode (1) and the law's weight g (safety/)
])


class MasterNode:
    """Pure cores wired together; the runtime owns the clock, the bus and the recorder."""

    def __init__(self, cfg: Experiment, name: str, device: MasterDevice):
        if name not in ("m1", "m2"):
            raise ValueError(name)
        self.name = name
        self.other = "m2" if name == "m1" else "m1"
        mc = getattr(cfg, name)
        self.alpha = cfg.alpha
        self.Ts = cfg.timing.Ts
        self.device = device
        self.arm = ArmModel(mc.device)
        self.params = MasterParams.from_config(mc.impedance, mc.force_limit)
        imp = mc.impedance
        self.obs_model = make_observer(imp.M, imp.B, imp.K, +1.0, self.Ts, mc.observer)
        self.obs_state = initial_state(self.obs_model)
        self.use_sensor = mc.force_source == "sensor"
        self.beta = lowpass_coefficient(mc.noise.acc_cutoff, self.Ts)
        self.diff = DiffState(Z2, Z2)
        self.r_prev = Z2
        self.seq = 0
        self.columns = MASTER_COLUMNS
        self.guard = SafetyGuard(cfg.safety, name, ("slave", self.other), self.Ts)
        self.safe_damping = cfg.safety.master_damping

    def tick(self, t_ns: int, peers: dict, row: np.ndarray | None, links: dict | None = None) -> MasterState:
        """links: per peer (last arrival, last release) [ns] for the watchdog (Inbox.links())."""
        g = self.guard.update(t_ns, links) if links is not None else self.guard.engage.step(False)
        obs = self.device.observe()
        terms = self.arm.terms(obs.q, obs.qd)
        s: SlaveState | None = peers.get("slave")
        o: MasterState | None = peers.get(self.other)
        f_e = s.f_e if s is not None else Z2
        f_ho = o.f_h if o is not None else Z2
        r = reflected_force(self.alpha, self.name, f_e, f_ho)
        self.obs_state = observer_step(self.obs_model, self.obs_state, -self.r_prev, obs.x, obs.xd)
        f_hat = self.obs_state.force
        f_used = obs.force if self.use_sensor else f_hat
        self.diff = diff_step(self.diff, obs.xd, self.Ts, self.beta)
        r_applied = g * r if g < 1.0 else r          # safe mode: the reflected force ramps to zero
        f_c, a_m, saturated = master_step(self.params, terms, obs.x, obs.xd, f_used, r_applied)
        if g < 1.0:                                   # ... and damping fades in
            f_c, sat2 = limit_norm(master_safe_force(f_c, obs.xd, g, self.safe_damping), self.params.force_limit)
            saturated = saturated or sat2
        self.guard.limited += bool(saturated)
        self.device.command_force(f_c)
        self.r_prev = r_applied
        self.seq += 1
        msg = MasterState(self.name, self.seq, t_ns, obs.x, obs.xd, self.diff.a, a_m, f_used.copy())
        if row is not None:
            c = self.columns.slices
            tr = self.device.truth()
            row[c["t"]] = t_ns * 1e-9
            row[c["x"]] = tr.x if tr is not None else obs.x
            row[c["xd"]] = tr.xd if tr is not None else obs.xd
            row[c["x_meas"]] = obs.x
            row[c["xd_meas"]] = obs.xd
            row[c["acc"]] = self.diff.a
            row[c["a_model"]] = a_m
            row[c["F_h"]] = tr.force if tr is not None else obs.force
            row[c["F_h_sensor"]] = obs.force
            row[c["F_h_hat"]] = f_hat
            row[c["F_h_used"]] = f_used
            row[c["r"]] = r
            x_s = s.x if s is not None else Z2
            x_o = o.x if o is not None else Z2
            row[c["x_des"]] = (self.alpha * x_s + (1 - self.alpha) * x_o if self.name == "m1"
                               else self.alpha * x_o + (1 - self.alpha) * x_s)
            row[c["rx_x_s"]] = x_s
            row[c["rx_F_e"]] = f_e
            row[c["rx_x_o"]] = x_o
            row[c["rx_F_h_o"]] = f_ho
            row[c["F_cmd"]] = f_c
            row[c["saturated"]] = saturated
            row[c["rx_seq_s"]] = s.seq if s is not None else 0
            row[c["rx_seq_o"]] = o.seq if o is not None else 0
            row[c["safe"]] = self.guard.safe
            row[c["engage"]] = g
        return msg
