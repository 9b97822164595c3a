"""The direct scheme's ticks (control/baseline.py): the masters render r_i, the slave's PD
tracks the alpha-weighted received master positions and velocities."""

from __future__ import annotations

from dualtele.control.baseline import pd_axis
from dualtele.devices.interfaces import OBS_X, OBS_XD
from dualtele.jit import kernel
from dualtele.nodes.baseline import (J_M1, J_M2, Q_AL, Q_B, Q_K, R_X, R_XD, Law, desired_hand_force,
                                     master_begin, master_end, slave_begin, slave_end)


@kernel
def direct_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    fu0, fu1 = master_begin(p, s, coef, tm, obs)
    r0, r1 = desired_hand_force(p, ix, row)                            # eqs. 10-11, rendered as is
    master_end(p, s, ix, obs, tr, row, t, g, safe, r0, r1, g, r0, r1, fu0, fu1)


@kernel
def reference(p, ix, row, a):
    """x_ref, v_ref on axis a: alpha x_m1^{d1} + (1 - alpha) x_m2^{d2} (eq. 4), and the velocities."""
    al = p[Q_AL]
    return (al * row[ix[J_M1 + R_X] + a] + (1.0 - al) * row[ix[J_M2 + R_X] + a],
            al * row[ix[J_M1 + R_XD] + a] + (1.0 - al) * row[ix[J_M2 + R_XD] + a])


@kernel
def direct_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    fu0, fu1 = slave_begin(p, s, coef, tm, obs, hold_now)
    xr0, vr0 = reference(p, ix, row, 0)
    xr1, vr1 = reference(p, ix, row, 1)
    fs0 = pd_axis(p[Q_K], p[Q_B], xr0, vr0, obs[OBS_X], obs[OBS_XD])
    fs1 = pd_axis(p[Q_K], p[Q_B], xr1, vr1, obs[OBS_X + 1], obs[OBS_XD + 1])
    slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xr0, xr1, fs0, fs1, fu0, fu1)


MASTER = Law(direct_master_tick)
SLAVE = Law(direct_slave_tick)
