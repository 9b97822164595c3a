"""The wave scheme's ticks (control/wave.py): a wave line on each channel d1, d2, d3.

Master i is the master end of its line to the slave and an end of the line d3 (master 1 its
master end, master 2 its far end); it renders the sum of the two lines' forces. The slave is
the far end of d1 and d2, joined by the alpha-weighted junction its PD follows. Each end
records the energy it has put into each line, sum Ts (|out|^2 - |in|^2) / 2.

Each received wave sample is used once: a tick that brings no newer message from a peer
(its sequence number unchanged: jitter, loss, a stall) sees a zero wave from it. Holding the
last wave instead would count its energy twice and make the line active; a zero wave is
what a matched, silent line delivers.
"""

from __future__ import annotations

from dualtele.devices.interfaces import OBS_X, OBS_XD
from dualtele.jit import kernel
from dualtele.control.wave import far_end, junction_axis, master_end as wave_master_end, power
from dualtele.nodes.baseline import (I_LAW, J_LAW, P_LAW, P_TS, Q_AL, Q_B, Q_K, Q_LAW, Q_TS, S_LAW, T_LAW, Law,
                                     desired_hand_force, master_begin, master_end, slave_begin, slave_end)

# master: parameters b, b_masters, which end of d3 (0: master end, 1: far end); state E_s, E_o,
# the sequence numbers of the last waves used
P_B, P_B3, P_FAR = P_LAW, P_LAW + 1, P_LAW + 2
S_ES, S_EO, S_QS, S_QO = S_LAW, S_LAW + 1, S_LAW + 2, S_LAW + 3
M_ROW = ("wave_s", "wave_o", "F_w_s", "F_w_o", "E_s", "E_o")
(I_WS, I_WO, I_FWS, I_FWO, I_ES, I_EO, I_IN_S, I_IN_O, I_SEQ_S, I_SEQ_O) = range(I_LAW, I_LAW + len(M_ROW) + 4)
# slave: parameter b; state x_w (2), E_m1, E_m2, the sequence numbers of the last waves used
Q_BW = Q_LAW
T_XW, T_E1, T_E2, T_Q1, T_Q2 = T_LAW, T_LAW + 2, T_LAW + 3, T_LAW + 4, T_LAW + 5
S_ROW = ("wave_m1", "wave_m2", "E_m1", "E_m2")
(J_W1, J_W2, J_E1, J_E2, J_IN_1, J_IN_2, J_SEQ_1, J_SEQ_2) = range(J_LAW, J_LAW + len(S_ROW) + 4)


@kernel
def fresh(s, k, row, seq):
    """1.0 if the peer's newest message (its sequence number at row[seq]) was not used yet, else 0.0."""
    if row[seq] != s[k]:
        s[k] = row[seq]
        return 1.0
    return 0.0


@kernel
def wave_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    fu0, fu1 = master_begin(p, s, coef, tm, obs)
    r0, r1 = desired_hand_force(p, ix, row)                            # the objective (eqs. 7-8)
    b, b3 = p[P_B], p[P_B3]
    ks, ko = fresh(s, S_QS, row, ix[I_SEQ_S]), fresh(s, S_QO, row, ix[I_SEQ_O])
    v0, v1 = ks * row[ix[I_IN_S]], ks * row[ix[I_IN_S] + 1]           # the slave's wave, used once
    q0, q1 = ko * row[ix[I_IN_O]], ko * row[ix[I_IN_O] + 1]           # the other master's
    fs0, u0 = wave_master_end(b, obs[OBS_XD], v0)
    fs1, u1 = wave_master_end(b, obs[OBS_XD + 1], v1)
    fo0, fo1, w0, w1 = 0.0, 0.0, 0.0, 0.0
    if b3 > 0.0:
        if p[P_FAR] > 0.0:
            fo0, w0 = far_end(b3, obs[OBS_XD], q0)
            fo1, w1 = far_end(b3, obs[OBS_XD + 1], q1)
        else:
            fo0, w0 = wave_master_end(b3, obs[OBS_XD], q0)
            fo1, w1 = wave_master_end(b3, obs[OBS_XD + 1], q1)
    master_end(p, s, ix, obs, tr, row, t, g, safe, fs0 + fo0, fs1 + fo1, g, r0, r1, fu0, fu1)
    Ts = p[P_TS]
    s[S_ES] += Ts * power(u0, u1, v0, v1)
    s[S_EO] += Ts * power(w0, w1, q0, q1)
    row[ix[I_WS]], row[ix[I_WS] + 1] = u0, u1
    row[ix[I_WO]], row[ix[I_WO] + 1] = w0, w1
    row[ix[I_FWS]], row[ix[I_FWS] + 1] = fs0, fs1
    row[ix[I_FWO]], row[ix[I_FWO] + 1] = fo0, fo1
    row[ix[I_ES]], row[ix[I_EO]] = s[S_ES], s[S_EO]


@kernel
def wave_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    fu0, fu1 = slave_begin(p, s, coef, tm, obs, hold_now)
    b, al, K, B, Ts = p[Q_BW], p[Q_AL], p[Q_K], p[Q_B], p[Q_TS]
    k1, k2 = fresh(s, T_Q1, row, ix[J_SEQ_1]), fresh(s, T_Q2, row, ix[J_SEQ_2])
    i1, i2 = ix[J_IN_1], ix[J_IN_2]
    u10, u11, u20, u21 = k1 * row[i1], k1 * row[i1 + 1], k2 * row[i2], k2 * row[i2 + 1]
    vw0, xw0, fs0, a0, c0 = junction_axis(b, al, 1.0 - al, u10, u20, K, B, Ts, s[T_XW], obs[OBS_X], obs[OBS_XD])
    vw1, xw1, fs1, a1, c1 = junction_axis(b, al, 1.0 - al, u11, u21, K, B, Ts, s[T_XW + 1], obs[OBS_X + 1],
                                          obs[OBS_XD + 1])
    s[T_XW], s[T_XW + 1] = xw0, xw1
    slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xw0, xw1, fs0, fs1, fu0, fu1)
    s[T_E1] += Ts * power(a0, a1, u10, u11)
    s[T_E2] += Ts * power(c0, c1, u20, u21)
    row[ix[J_W1]], row[ix[J_W1] + 1] = a0, a1
    row[ix[J_W2]], row[ix[J_W2] + 1] = c0, c1
    row[ix[J_E1]], row[ix[J_E2]] = s[T_E1], s[T_E2]


def _master_params(cfg, name: str):
    w = cfg.schemes.wave
    return (w.b, w.b_masters, 1.0 if name == "m2" else 0.0)


MASTER = Law(wave_master_tick, M_ROW, (("slave", "wave_{me}"), ("other", "wave_o"), ("slave", "seq"), ("other", "seq")),
             _master_params)
SLAVE = Law(wave_slave_tick, S_ROW, (("m1", "wave_s"), ("m2", "wave_s"), ("m1", "seq"), ("m2", "seq")),
            lambda cfg, name: (cfg.schemes.wave.b,))
