"""Slave sliding-mode impedance controller (eqs. 14-22), as a pure step.

Tracking error (eqs. 15-17), from the latest received master states:
    e = x_s - alpha x_m1^{d1} - (1 - alpha) x_m2^{d2},  ed likewise with the received velocities
Sliding variable (eq. 19, the scaled integral of the impedance error eq. 18):
    S = ed + (B_sd/M_sd) e + (K_sd/M_sd) int(e) + (1/M_sd) int(F_e),   S(0) = 0
Commanded acceleration (eqs. 20-21 simplified; eq. A2 typo resolved):
    a_s = alpha A_m1 + (1 - alpha) A_m2 - (B_sd ed + K_sd e + F_e)/M_sd - K_slid sat(S/phi)
applied by computed torque with F_ext = F_e, so that dS/dt = -K_slid sat(S/phi) (eq. 22).
A_mi is the master acceleration received (measured by default, the model a_mi with
feedforward "model"). The integrals use the rectangle rule over the sample time Ts, the
controller's own clock period; no delay value is used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dualtele.config import Slave
from dualtele.control.computed_torque import computed_torque
from dualtele.devices.arm import Terms


@dataclass(frozen=True, slots=True)
class SlaveParams:
    alpha: float
    M: float
    B: float
    K: float
    K_slid: float
    phi: float
    Ts: float
    torque_limit: float

    @classmethod
    def from_config(cls, s: Slave, alpha: float, Ts: float) -> "SlaveParams":
        return cls(alpha, s.impedance.M, s.impedance.B, s.impedance.K, s.K_slid, s.phi, Ts, s.torque_limit)


class SlaveCtlState(NamedTuple):
    int_e: np.ndarray      # (2,) m s
    int_fe: np.ndarray     # (2,) N s

    @classmethod
    def zero(cls) -> "SlaveCtlState":
        return cls(np.zeros(2), np.zeros(2))


class Reference(NamedTuple):
    """What the slave received from the masters (zeros until a first message arrives)."""
    x_m1: np.ndarray
    xd_m1: np.ndarray
    A_m1: np.ndarray
    x_m2: np.ndarray
    xd_m2: np.ndarray
    A_m2: np.ndarray


class SlaveOut(NamedTuple):
    tau: np.ndarray
    a_s: np.ndarray
    x_sd: np.ndarray       # eq. 4 as the slave sees it
    e: np.ndarray
    ed: np.ndarray
    S: np.ndarray
    saturated: bool


def sat(z: np.ndarray) -> np.ndarray:
    return np.clip(z, -1.0, 1.0)


def slave_step(p: SlaveParams, s: SlaveCtlState, t: Terms, x: np.ndarray, xd: np.ndarray,
               f_e: np.ndarray, ref: Reference) -> tuple[SlaveOut, SlaveCtlState]:
    al, be = p.alpha, 1.0 - p.alpha
    x_sd = al * ref.x_m1 + be * ref.x_m2
    e = x - x_sd
    ed = xd - (al * ref.xd_m1 + be * ref.xd_m2)
    int_e = s.int_e + p.Ts * e
    int_fe = s.int_fe + p.Ts * f_e
    S = ed + (p.B / p.M) * e + (p.K / p.M) * int_e + int_fe / p.M
    a_s = (al * ref.A_m1 + be * ref.A_m2 - (p.B * ed + p.K * e + f_e) / p.M
           - p.K_slid * sat(S / p.phi))
    tau = computed_torque(t, a_s, f_e)
    m = float(np.max(np.abs(tau)))
    saturated = m > p.torque_limit
    if saturated:
        tau = tau * (p.torque_limit / m)
    return SlaveOut(tau, a_s, x_sd, e, ed, S, saturated), SlaveCtlState(int_e, int_fe)
