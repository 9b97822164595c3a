"""The paper's scheme: impedance-controlled masters with feedback linearisation and a Kalman
force observer (eqs. 10-13, 36-49; nodes/master.py) and the sliding-mode impedance law on the
slave (eqs. 14-22; nodes/slave.py). Its parameters live in the `m1`, `m2` and `slave` blocks;
the stability analyses model it (analysis/, docs/stability.md)."""

from __future__ import annotations

from dualtele.nodes.master import MASTER
from dualtele.nodes.slave import SLAVE
from dualtele.schemes.registry import LinearModel, Panel, Scheme
from dualtele.topology import (E, ED, ENGAGE, F_E, F_E_SENSOR, F_E_USED, F_ED, F_H, F_H_SENSOR, F_H_USED, SAFE, SAT_M,
                               SAT_S, T, TAU, X, X_DES, X_MEAS, X_SD, XD, XD_MEAS, Signal)

MASTER_SIGNALS = (
    T, X_MEAS, XD_MEAS,
    Signal("acc", 2, "m/s^2", "measured acceleration: low-passed finite difference of xd_meas", True, "acceleration"),
    Signal("a_model", 2, "m/s^2", "model acceleration a_m of eqs. 12-13", True, "acceleration"),
    F_H_USED, X, XD, F_H, F_H_SENSOR,
    Signal("F_h_hat", 2, "N", "Kalman observer estimate of the hand force (eqs. 36-49)", symbol="F_h{i}_hat"),
    Signal("r", 2, "N", "reflected force r_i = the desired hand force F_hid (eqs. 7, 8, 10, 11)", symbol="F_hd{i}"),
    X_DES,
    Signal("F_cmd", 2, "N", "Cartesian force command sent to the device (eqs. 12, 13)"),
    SAT_M, SAFE, ENGAGE,
)

SLAVE_SIGNALS = (
    T, X_MEAS, XD_MEAS, F_E_USED, X, XD, F_E, F_E_SENSOR,
    Signal("F_e_hat", 2, "N", "Kalman observer estimate of the environment force", symbol="F_e_hat"),
    X_SD, E, ED,
    Signal("S", 2, "m/s", "sliding variable (eq. 19)", symbol="S"),
    Signal("a_s", 2, "m/s^2", "commanded tip acceleration (eqs. 20, 21)"),
    F_ED, TAU, SAT_S, SAFE, ENGAGE,
)


SCHEME = Scheme(
    name="paper", wire=0, colour="tab:blue",
    doc="the sliding-mode impedance law, eqs. 10-22 (Shahbazi et al.)",
    signals={"master": MASTER_SIGNALS, "slave": SLAVE_SIGNALS},
    master=MASTER, slave=SLAVE,
    panel=Panel("S", "$S$", "sliding variable S"),
    model=LinearModel("dualtele.analysis.hybrid:params_from_config", "docs/stability.md"),
)
