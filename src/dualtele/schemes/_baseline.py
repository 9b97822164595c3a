"""What the baseline schemes (direct, wave, tdpa) share in their declarations: the signals
each role records (the paper's measured and objective signals under the same names, so that
every scheme is measured the same way; the scheme's own between the objectives and the
command), the slave PD's config block and the report's tracking-error panel. Not a scheme
(its name starts with `_`)."""

from __future__ import annotations

from dualtele.config.base import Q, Strict
from dualtele.schemes.registry import Panel
from dualtele.topology import (E, ED, ENGAGE, F_E, F_E_SENSOR, F_E_USED, F_ED, F_H, F_H_SENSOR, F_H_USED, SAFE, SAT_M,
                               SAT_S, T, TAU, X, X_DES, X_MEAS, X_SD, XD, XD_MEAS, Signal)


class SlavePD(Strict):
    """The baselines' slave law: F_s = K (x_ref - x_s) + B (v_ref - xd_s), tau = J^T F_s + h."""
    K: float = Q(1000.0, "N/m", "stiffness of the slave's Cartesian PD", gt=0)
    B: float = Q(60.0, "N s/m", "damping of the slave's Cartesian PD", ge=0)


# Waves and energies carry no magnitude limit of their own (finite only): a wave's bound
# depends on its impedance, and the force and velocity it encodes are bounded where measured.
DEVICE_HAT = Signal("F_h_hat", 2, "N", "Kalman observer estimate of the hand force (device model m_dev, input F_cmd)",
                    symbol="F_h{i}_hat")
R_DES = Signal("r", 2, "N", "desired hand force F_hid (eqs. 7, 8): the eqs. 10-11 sum of received forces",
               symbol="F_hd{i}")
F_CMD = Signal("F_cmd", 2, "N", "Cartesian force command sent to the device")
ROBOT_HAT = Signal("F_e_hat", 2, "N", "Kalman observer estimate of the environment force (nominal mass, input F_s)",
                   symbol="F_e_hat")
X_REF = Signal("x_ref", 2, "m", "the position the slave's PD tracks")
F_S = Signal("F_s", 2, "N", "the slave's PD force command (tau = J^T F_s + h)")
PANEL = Panel("e", "$e = x_s - x_{sd}$", "tracking error e")
CONFIG = {"slave_pd": SlavePD}
M_ENDS = (("s", "the slave"), ("o", "the other master"))
S_ENDS = (("m1", "master 1"), ("m2", "master 2"))


def signals(master_extra: tuple = (), slave_extra: tuple = ()) -> dict:
    return {
        "master": (T, X_MEAS, XD_MEAS, F_H_USED, X, XD, F_H, F_H_SENSOR, DEVICE_HAT, R_DES, X_DES,
                   *master_extra, F_CMD, SAT_M, SAFE, ENGAGE),
        "slave": (T, X_MEAS, XD_MEAS, F_E_USED, X, XD, F_E, F_E_SENSOR, ROBOT_HAT, X_SD, X_REF, E, ED, F_ED,
                  F_S, *slave_extra, TAU, SAT_S, SAFE, ENGAGE),
    }


def per_channel(name: str, width: int, unit: str, doc: str, ends: tuple, sent: bool = False) -> tuple:
    """One signal per channel end: `<name>_<end>` (a master's ends: s, o; the slave's: m1, m2)."""
    return tuple(Signal(f"{name}_{e}", width, unit, doc.format(end=w), sent) for e, w in ends)
