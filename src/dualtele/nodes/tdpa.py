"""The TDPA scheme's ticks (control/tdpa.py): the direct scheme with a passivity observer and
controller at both ends of every channel.

Master i: impedance-type controllers on its channel to the slave (effort w_e,i F_e^{d_i})
and on d3 (effort w_o,i F_h,o^{d3}); the device renders their sum. Slave: admittance-type
controllers on d1 and d2 (effort w_i F_e, flow the received velocity of master i); the
velocity each takes off its master's reference is integrated into a position offset, so the
PD tracks x_ref = sum_i w_i (x_mi^{d_i} + offset_i) with v_ref = sum_i w_i v_i'.
"""

from __future__ import annotations

from dualtele.control.baseline import pd_axis
from dualtele.control.tdpa import admittance_pc, book, impedance_pc
from dualtele.devices.interfaces import OBS_X, OBS_XD
from dualtele.jit import kernel
from dualtele.nodes.baseline import (I_LAW, I_RX_O_FH, I_RX_S_FE, J_LAW, J_M1, J_M2, P_LAW, P_TS, P_WFE, P_WFO, Q_AL,
                                     Q_B, Q_K, Q_LAW, Q_TS, R_X, R_XD, S_LAW, T_LAW, Law, desired_hand_force,
                                     master_begin, master_end, slave_begin, slave_end)

# master: parameter `control`; state [E_in, E_out] per channel (s, o), E_pc per channel
P_ON = P_LAW
S_ES, S_EO, S_PCS, S_PCO = S_LAW, S_LAW + 2, S_LAW + 4, S_LAW + 5
M_ROW = ("E_in_s", "E_in_o", "E_out_s", "E_out_o", "E_pc_s", "E_pc_o", "F_pc")
(I_INS, I_INO, I_OUTS, I_OUTO, I_PCS, I_PCO, I_FPC, I_REM_S, I_REM_O) = range(I_LAW, I_LAW + len(M_ROW) + 2)
# slave: state [E_in, E_out] per channel (m1, m2), E_pc per channel, position offsets (2 per channel)
Q_ON = Q_LAW
T_E1, T_E2, T_PC1, T_PC2, T_OFF1, T_OFF2 = T_LAW, T_LAW + 2, T_LAW + 4, T_LAW + 5, T_LAW + 6, T_LAW + 8
S_ROW = ("E_in_m1", "E_in_m2", "E_out_m1", "E_out_m2", "E_pc_m1", "E_pc_m2", "v_pc")
(J_IN1, J_IN2, J_OUT1, J_OUT2, J_PC1, J_PC2, J_VPC, J_REM1, J_REM2) = range(J_LAW, J_LAW + len(S_ROW) + 2)


@kernel
def tdpa_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    fu0, fu1 = master_begin(p, s, coef, tm, obs)
    r0, r1 = desired_hand_force(p, ix, row)                            # eqs. 10-11 (before the controllers)
    Ts, on = p[P_TS], p[P_ON] > 0.0
    v0, v1 = obs[OBS_XD], obs[OBS_XD + 1]
    fe, fo = ix[I_RX_S_FE], ix[I_RX_O_FH]
    es, eo = s[S_ES:S_ES + 2], s[S_EO:S_EO + 2]
    a0, a1, bs = impedance_pc(g * p[P_WFE] * row[fe], g * p[P_WFE] * row[fe + 1], v0, v1, row[ix[I_REM_S]],
                              es[1], Ts, on)
    c0, c1, bo = impedance_pc(g * p[P_WFO] * row[fo], g * p[P_WFO] * row[fo + 1], v0, v1, row[ix[I_REM_O]],
                              eo[1], Ts, on)
    k = master_end(p, s, ix, obs, tr, row, t, g, safe, a0 + c0, a1 + c1, 1.0, r0, r1, fu0, fu1)
    book(k * (a0 * v0 + a1 * v1), Ts, es)                              # the force actually applied
    book(k * (c0 * v0 + c1 * v1), Ts, eo)
    vv = v0 * v0 + v1 * v1
    s[S_PCS] += Ts * k * bs * vv
    s[S_PCO] += Ts * k * bo * vv
    row[ix[I_INS]], row[ix[I_INO]] = es[0], eo[0]
    row[ix[I_OUTS]], row[ix[I_OUTO]] = es[1], eo[1]
    row[ix[I_PCS]], row[ix[I_PCO]] = s[S_PCS], s[S_PCO]
    row[ix[I_FPC]], row[ix[I_FPC] + 1] = k * (bs + bo) * v0, k * (bs + bo) * v1


@kernel
def tdpa_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    fu0, fu1 = slave_begin(p, s, coef, tm, obs, hold_now)
    al, Ts, on = p[Q_AL], p[Q_TS], p[Q_ON] > 0.0
    xr0, xr1, vr0, vr1, d0, d1 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(2):
        w = al if i == 0 else 1.0 - al
        m = ix[J_M1 + R_X] if i == 0 else ix[J_M2 + R_X]               # the master's x_meas, xd_meas
        mv = ix[J_M1 + R_XD] if i == 0 else ix[J_M2 + R_XD]
        e = s[T_E1:T_E1 + 2] if i == 0 else s[T_E2:T_E2 + 2]
        off = T_OFF1 if i == 0 else T_OFF2
        f0, f1 = w * fu0, w * fu1
        u0, u1 = row[mv], row[mv + 1]
        q0, q1, gam = admittance_pc(f0, f1, u0, u1, row[ix[J_REM1] if i == 0 else ix[J_REM2]], e[1], Ts, on)
        book(-(f0 * q0 + f1 * q1), Ts, e)
        s[T_PC1 + i] += Ts * gam * (f0 * f0 + f1 * f1)
        s[off] += Ts * (q0 - u0)
        s[off + 1] += Ts * (q1 - u1)
        xr0 += w * (row[m] + s[off])
        xr1 += w * (row[m + 1] + s[off + 1])
        vr0, vr1 = vr0 + w * q0, vr1 + w * q1
        d0, d1 = d0 + w * (q0 - u0), d1 + w * (q1 - u1)
    fs0 = pd_axis(p[Q_K], p[Q_B], xr0, vr0, obs[OBS_X], obs[OBS_XD])
    fs1 = pd_axis(p[Q_K], p[Q_B], xr1, vr1, obs[OBS_X + 1], obs[OBS_XD + 1])
    slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xr0, xr1, fs0, fs1, fu0, fu1)
    row[ix[J_IN1]], row[ix[J_IN2]] = s[T_E1], s[T_E2]
    row[ix[J_OUT1]], row[ix[J_OUT2]] = s[T_E1 + 1], s[T_E2 + 1]
    row[ix[J_PC1]], row[ix[J_PC2]] = s[T_PC1], s[T_PC2]
    row[ix[J_VPC]], row[ix[J_VPC] + 1] = -d0, -d1


def _on(cfg, name: str):
    return (1.0 if cfg.schemes.tdpa.control else 0.0,)


MASTER = Law(tdpa_master_tick, M_ROW, (("slave", "E_in_{me}"), ("other", "E_in_o")), _on)
SLAVE = Law(tdpa_slave_tick, S_ROW, (("m1", "E_in_s"), ("m2", "E_in_s")), _on)
