"""Position-position bilateral teleoperation for two operators, as one scheme module.

Each master is pulled towards the slave's delayed position by a spring-damper (no force is
sensed or sent: the operator feels the slave through the position error); the slave's PD
tracks the alpha-weighted delayed master positions x_ref = alpha x_m1 + (1 - alpha) x_m2.
Run it with `dualtele run examples/pp/pp.yaml --out runs/pp` (docs/extending.md).
"""

from dualtele.plugin import (BASELINE_CONFIG, MASTER_INDEX, MASTER_PARAMS, MASTER_STATE, MI, OBS, PD_SLAVE_INDEX,
                             PD_SLAVE_PARAMS, PDP, SLAVE_STATE, TRACKING_PANEL, Entry, Field, Law, Q, Scheme, Strict,
                             baseline_signals, kernel, master_end, node_begin, pack_pd, pd_axis, reference, slave_begin,
                             slave_end)


class PPCfg(Strict):
    """schemes.pp: the coupling each master renders."""
    K: float = Q(200.0, "N/m", "stiffness pulling each master to the slave's position", ge=0)
    B: float = Q(5.0, "N s/m", "damping on the master-slave velocity difference", ge=0)


PP_PARAMS = MASTER_PARAMS.extend("pp master params", (
    Field("K_pp", 1, "N/m", "the coupling stiffness"),
    Field("B_pp", 1, "N s/m", "the coupling damping"),
))
PP_INDEX = MASTER_INDEX.extend("pp master index", (Entry("s_xd", "rx_slave_xd_meas"),))
P, I = PP_PARAMS.at, PP_INDEX.at


@kernel
def pp_master_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe):
    fu0, fu1 = node_begin(p, s, coef, tm, obs)
    xs, vs = ix[MI.s_x], ix[I.s_xd]
    f0 = p[P.K_pp] * (obs[OBS.x] - row[xs]) + p[P.B_pp] * (obs[OBS.xd] - row[vs])        # opposes the hand
    f1 = p[P.K_pp] * (obs[OBS.x + 1] - row[xs + 1]) + p[P.B_pp] * (obs[OBS.xd + 1] - row[vs + 1])
    master_end(p, s, ix, obs, tr, row, t, g, safe, f0, f1, g, f0, f1, fu0, fu1)


@kernel
def pp_slave_tick(p, s, coef, tm, ix, obs, tr, row, t, g, safe, hold_now):
    fu0, fu1 = slave_begin(p, s, coef, tm, obs, hold_now)
    xr0, vr0 = reference(p, ix, row, 0)                       # alpha-weighted master positions
    xr1, vr1 = reference(p, ix, row, 1)
    fs0 = pd_axis(p[PDP.K_pd], p[PDP.B_pd], xr0, vr0, obs[OBS.x], obs[OBS.xd])
    fs1 = pd_axis(p[PDP.K_pd], p[PDP.B_pd], xr1, vr1, obs[OBS.x + 1], obs[OBS.xd + 1])
    slave_end(p, s, tm, ix, obs, tr, row, t, g, safe, xr0, xr1, fs0, fs1, fu0, fu1)


def _master_params(cfg, node):
    return dict(K_pp=cfg.schemes.pp.K, B_pp=cfg.schemes.pp.B)


SCHEME = Scheme(
    name="pp", colour="tab:orange",
    doc="position-position: masters coupled to the slave's position, the slave tracking alpha-weighted masters",
    signals=baseline_signals(),
    master=Law("pp_master", "master", pp_master_tick, PP_PARAMS, MASTER_STATE, PP_INDEX, _master_params),
    slave=Law("pp_slave", "slave", pp_slave_tick, PD_SLAVE_PARAMS, SLAVE_STATE, PD_SLAVE_INDEX,
              lambda cfg, node: pack_pd(cfg)),
    panel=TRACKING_PANEL, config={**BASELINE_CONFIG, "pp": PPCfg},
)
