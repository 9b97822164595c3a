"""Master impedance controller (eqs. 10-13), as pure functions.

Reflected force (eqs. 10, 11 with the eq. 8 reading for master 2):
    r_1 = alpha F_e^{d1} + (1 - alpha) F_h2^{d3},   r_2 = alpha F_h1^{d3} + (1 - alpha) F_e^{d2}
Model acceleration:  a_m = (F_h - r - B_d xd - K_d x) / M_d
Control (eq. 12/13): computed torque with a = a_m and F_ext = -F_h, so that
    M_d xdd + B_d xd + K_d x = F_h - r.
No delay appears anywhere: r is built from the latest received values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualtele.config import Impedance
from dualtele.control.computed_torque import computed_torque, torque_to_tip_force
from dualtele.devices.arm import Terms


@dataclass(frozen=True, slots=True)
class MasterParams:
    M: float
    B: float
    K: float
    force_limit: float

    @classmethod
    def from_config(cls, imp: Impedance, force_limit: float) -> "MasterParams":
        return cls(imp.M, imp.B, imp.K, force_limit)


def reflected_force(alpha: float, which: str, f_e: np.ndarray, f_h_other: np.ndarray) -> np.ndarray:
    """r_i (eqs. 10-11; eq. 11 read as eq. 8): master 1 weighs F_e by alpha, master 2 by 1-alpha."""
    if which == "m1":
        return alpha * f_e + (1.0 - alpha) * f_h_other
    return alpha * f_h_other + (1.0 - alpha) * f_e


def model_acceleration(p: MasterParams, x: np.ndarray, xd: np.ndarray, f_h: np.ndarray, r: np.ndarray) -> np.ndarray:
    """a_mi of eqs. 12-13: the acceleration of the desired impedance (eq. 10/11)."""
    return (f_h - r - p.B * xd - p.K * x) / p.M


def master_step(p: MasterParams, t: Terms, x: np.ndarray, xd: np.ndarray, f_h: np.ndarray,
                r: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """eq. 12/13 -> (tip force command, a_m, saturated?)."""
    a_m = model_acceleration(p, x, xd, f_h, r)
    f_c = torque_to_tip_force(t, computed_torque(t, a_m, -f_h))
    n = float(np.hypot(f_c[0], f_c[1]))
    if n > p.force_limit:
        return f_c * (p.force_limit / n), a_m, True
    return f_c, a_m, False
