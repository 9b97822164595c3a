"""The direct scheme: force reflection without compensation. The masters render r_i (the
received forces, eqs. 10-11) as they are; the slave's PD (control/baseline.py) tracks the
alpha-weighted received master positions and velocities. Its parameters: `schemes.slave_pd`."""

from __future__ import annotations

from dualtele.control.baseline import pd_axis
from dualtele.devices.interfaces import OBS
from dualtele.jit import kernel
from dualtele.nodes.baseline import PD_SLAVE_INDEX, PD_SLAVE_PARAMS, PDP, master_end, pack_pd, reference, slave_end
from dualtele.nodes.common import (MASTER_INDEX, MASTER_PARAMS, MASTER_STATE, SLAVE_STATE, Law, desired_hand_force,
                                   node_begin, slave_begin)
from dualtele.schemes import _baseline
from dualtele.schemes.registry import Scheme


@kernel
def direct_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    fu0, fu1 = node_begin(p, s, coef, tm, obs)
    r0, r1 = desired_hand_force(p, ix, row)                            # rendered as is
    master_end(p, s, ix, obs, tr, row, t, g, safe, r0, r1, g, r0, r1, fu0, fu1)


@kernel
def direct_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    fu0, fu1 = slave_begin(p, s, coef, tm, obs, hold_now)
    xr0, vr0 = reference(p, ix, row, 0)
    xr1, vr1 = reference(p, ix, row, 1)
    fs0 = pd_axis(p[PDP.K_pd], p[PDP.B_pd], xr0, vr0, obs[OBS.x], obs[OBS.xd])
    fs1 = pd_axis(p[PDP.K_pd], p[PDP.B_pd], xr1, vr1, obs[OBS.x + 1], obs[OBS.xd + 1])
    slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xr0, xr1, fs0, fs1, fu0, fu1)


SCHEME = Scheme(
    name="direct", wire=1, colour="tab:red",
    doc="force reflection without compensation (the masters render the received forces)",
    signals=_baseline.signals(),
    master=Law("direct_master", "master", direct_master_tick, MASTER_PARAMS, MASTER_STATE, MASTER_INDEX),
    slave=Law("direct_slave", "slave", direct_slave_tick, PD_SLAVE_PARAMS, SLAVE_STATE, PD_SLAVE_INDEX,
              lambda cfg, node: pack_pd(cfg)),
    panel=_baseline.PANEL, config=_baseline.CONFIG,
)
