"""Forward dynamics of an arm with a lumped tip load, integrated over one controller tick,
and the sensors read at the new state: compiled kernels over flat vectors.

eq. 1 in joint space with the load attached at the tip:
    M(q) qdd + h(q, qd) = tau + J^T (f - M_load xdd),   xdd = J qdd + Jdot qd
so  (M + J^T M_load J) qdd = tau - h + J^T (f - M_load Jdot qd).
Semi-implicit Euler over `substeps` steps with the command held (zero-order hold).

Vectors: the plant state (`PLANT_STATE`: q, qd, the last substep's tip acceleration and the force
the load put on the tip), the terms at the current state (devices/rr.py `T_*`), the device
parameters (`DEVICE_PARAMS`), the load (devices/load.py `LOAD_PARAMS`) and the command (a tip force, mapped by
J^T at every substep, or joint torques).
"""

from __future__ import annotations

from dualtele.blocks import Block, Field
from dualtele.devices.interfaces import OBS_F, OBS_Q, OBS_QD, OBS_X, OBS_XD, TRUTH_F, TRUTH_X, TRUTH_XD, TRUTH_XDD
from dualtele.devices.load import load_force
from dualtele.devices.rr import T_H, T_J, T_JDQD, T_M, T_X, T_XD, rr_terms
from dualtele.jit import kernel

PLANT_STATE = Block("plant state", (
    Field("q", 2, "rad", "the joint angles"),
    Field("qd", 2, "rad/s", "the joint rates"),
    Field("xdd", 2, "m/s^2", "the tip's acceleration"),
    Field("f_tip", 2, "N", "the load's force on the tip"),
))
DEVICE_PARAMS = Block("device params", (
    Field("closed", 1, "-", "1: closed-form terms, 0: Pinocchio's"),
    Field("force_cmd", 1, "-", "1: the command is a tip force, 0: joint torques"),
    Field("dt", 1, "s", "the tick"),
    Field("substeps", 1, "-", "substeps per tick"),
    Field("sign", 1, "-", "of the sensed force: +1 the load's force on the tip (a master's hand force), "
                          "-1 the force the tip exerts (the slave's F_e)"),
    Field("n_pos", 1, "m", "the position noise's std"),
    Field("n_vel", 1, "m/s", "the velocity noise's std"),
    Field("n_f", 1, "N", "the force noise's std"),
))
PS, DP = PLANT_STATE.at, DEVICE_PARAMS.at


@kernel
def plant_substep(dp, lp, st, tm, cmd, rest0, rest1, exo0, exo1, h_dt):
    """One substep of h_dt from the state `st` whose terms are `tm` (st advances in place;
    the caller then refreshes tm at the new state)."""
    f0, f1, m00, m01, m10, m11 = load_force(lp, tm[T_X], tm[T_X + 1], tm[T_XD], tm[T_XD + 1], rest0, rest1, exo0, exo1)
    j00, j01, j10, j11 = tm[T_J], tm[T_J + 1], tm[T_J + 2], tm[T_J + 3]
    if dp[DP.force_cmd] > 0.0:
        tau0 = j00 * cmd[0] + j10 * cmd[1]
        tau1 = j01 * cmd[0] + j11 * cmd[1]
    else:
        tau0, tau1 = cmd[0], cmd[1]
    jd0, jd1 = tm[T_JDQD], tm[T_JDQD + 1]
    g0 = f0 - (m00 * jd0 + m01 * jd1)
    g1 = f1 - (m10 * jd0 + m11 * jd1)
    r0 = tau0 - tm[T_H] + (j00 * g0 + j10 * g1)
    r1 = tau1 - tm[T_H + 1] + (j01 * g0 + j11 * g1)
    # J^T M_load J
    b00 = j00 * m00 + j10 * m10
    b01 = j00 * m01 + j10 * m11
    b10 = j01 * m00 + j11 * m10
    b11 = j01 * m01 + j11 * m11
    a00 = tm[T_M] + (b00 * j00 + b01 * j10)
    a01 = tm[T_M + 1] + (b00 * j01 + b01 * j11)
    a10 = tm[T_M + 2] + (b10 * j00 + b11 * j10)
    a11 = tm[T_M + 3] + (b10 * j01 + b11 * j11)
    det = a00 * a11 - a01 * a10
    qdd0 = (a11 / det) * r0 + (-a01 / det) * r1
    qdd1 = (-a10 / det) * r0 + (a00 / det) * r1
    x0 = j00 * qdd0 + j01 * qdd1 + jd0
    x1 = j10 * qdd0 + j11 * qdd1 + jd1
    st[PS.xdd] = x0
    st[PS.xdd + 1] = x1
    st[PS.f_tip] = f0 - (m00 * x0 + m01 * x1)
    st[PS.f_tip + 1] = f1 - (m10 * x0 + m11 * x1)
    st[PS.qd] = st[PS.qd] + h_dt * qdd0
    st[PS.qd + 1] = st[PS.qd + 1] + h_dt * qdd1
    st[PS.q] = st[PS.q] + h_dt * st[PS.qd]
    st[PS.q + 1] = st[PS.q + 1] + h_dt * st[PS.qd + 1]


@kernel
def sense(dp, st, tm, rnd, obs, tr):
    """The sensors at the current state (noise: one row of six standard normals) and the truth."""
    sign = dp[DP.sign]
    for i in range(2):
        f = sign * st[PS.f_tip + i]
        obs[OBS_Q + i] = st[PS.q + i]
        obs[OBS_QD + i] = st[PS.qd + i]
        obs[OBS_X + i] = tm[T_X + i] + dp[DP.n_pos] * rnd[i]
        obs[OBS_XD + i] = tm[T_XD + i] + dp[DP.n_vel] * rnd[2 + i]
        obs[OBS_F + i] = f + dp[DP.n_f] * rnd[4 + i]
        tr[TRUTH_X + i] = tm[T_X + i]
        tr[TRUTH_XD + i] = tm[T_XD + i]
        tr[TRUTH_XDD + i] = st[PS.xdd + i]
        tr[TRUTH_F + i] = f


@kernel
def plant_advance(coef, dp, lp, st, tm, cmd, rest, exo, k, rnd, obs, tr):
    """One controller tick with closed-form terms (dp[DP.closed] = 1): every substep, the
    terms at the new state, then the sensors. rest/exo: the hand's intent per tick (rows)."""
    kk = min(k, rest.shape[0] - 1)
    n = int(dp[DP.substeps])
    h_dt = dp[DP.dt] / n
    for _ in range(n):
        plant_substep(dp, lp, st, tm, cmd, rest[kk, 0], rest[kk, 1], exo[kk, 0], exo[kk, 1], h_dt)
        rr_terms(coef, st[PS.q:PS.q + 2], st[PS.qd:PS.qd + 2], tm)
    sense(dp, st, tm, rnd, obs, tr)
