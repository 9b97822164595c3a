"""What every law of a role shares: the declared blocks each law extends (parameters, state,
index table: dualtele/blocks.py) and the compiled pieces around a law — the arm terms and
the force observer before it, the writes of what the device sensed, of a master's reference,
desired position and command, and of a slave's desired force, torque and flags after it.

A law is a `Law` (a scheme's declaration names its two: dualtele/schemes/): its tick kernel, its blocks (the shared
ones extended with its own fields) and the packing of its own parameters from the config.
The shared fields come first and keep their offsets in every extension, so the kernels here
read any law's vectors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from dualtele.blocks import Block, Entry, Field, IndexTable, own
from dualtele.devices.interfaces import OBS, TRUTH
from dualtele.devices.rr import rr_terms
from dualtele.estimation.kalman import observer_update
from dualtele.jit import kernel
from dualtele.schemes import registry

# --- the blocks both roles start with
NODE_PARAMS = Block("node params", (
    Field("Ts", 1, "s", "the controller's sample time"),
    Field("closed", 1, "-", "1: closed-form arm terms in the kernel, 0: Pinocchio's, filled before it"),
    Field("truth", 1, "-", "1: the device reports the true state (simulation)"),
    Field("sensor", 1, "-", "1: the law uses the force sensor, 0: the observer's estimate (force_source)"),
    Field("obs_ext", 1, "-", "1: the recursive observer runs before the kernel, 0: the steady gain in it"),
    Field("obs_b1", 1, "s/kg", "the observer's input entry B[1] = Ts/m"),
    Field("obs_A", 16, "-", "the observer's A_aug, row-major"),
    Field("obs_K", 8, "-", "the observer's steady gain, row-major (4, 2); zero if recursive"),
))
NODE_STATE = Block("node state", (
    Field("X", 8, "-", "the observer state [x, xd, dF/dt, F] per axis, (4, 2) row-major"),
    Field("u_prev", 2, "N", "the observer's input: last tick's command force"),
))
NP, NS = NODE_PARAMS.at, NODE_STATE.at

# --- a master's
MASTER_PARAMS = NODE_PARAMS.extend("master params", (
    Field("w_fe", 1, "-", "weight of the received F_e in r"),
    Field("w_fo", 1, "-", "weight of the other operator's F_h in r"),
    Field("w_xs", 1, "-", "weight of the slave's position in x_des"),
    Field("w_xo", 1, "-", "weight of the other master's position in x_des"),
    Field("F_lim", 1, "N", "force_limit"),
    Field("damping", 1, "N s/m", "safety.master_damping: the safe mode's damping"),
))
MASTER_STATE = NODE_STATE
MASTER_INDEX = IndexTable("master index", own(
    "t", "x_meas", "xd_meas", "F_h_used", "x", "xd", "F_h", "F_h_sensor", "F_h_hat", "r", "x_des", "F_cmd",
    "saturated", "safe", "engage") + (
    Entry("s_x", "rx_slave_x_meas"), Entry("s_F_e", "rx_slave_F_e_used"),
    Entry("o_x", "rx_{other}_x_meas"), Entry("o_F_h", "rx_{other}_F_h_used")))
MP, MS, MI = MASTER_PARAMS.at, MASTER_STATE.at, MASTER_INDEX.at

# --- the slave's
SLAVE_PARAMS = NODE_PARAMS.extend("slave params", (
    Field("alpha", 1, "-", "the dominance factor"),
    Field("tau_lim", 1, "N m", "torque_limit"),
    Field("m_nom", 1, "kg", "the observer's nominal tip mass (mean apparent mass at home)"),
    Field("K_hold", 1, "N/m", "safety.hold_stiffness"),
    Field("B_hold", 1, "N s/m", "safety.hold_damping"),
))
SLAVE_STATE = NODE_STATE.extend("slave state", (
    Field("hold", 2, "m", "where the safe mode holds the tip"),
))
SLAVE_INDEX = IndexTable("slave index", own(
    "t", "x_meas", "xd_meas", "F_e_used", "x", "xd", "F_e", "F_e_sensor", "F_e_hat", "x_sd", "e", "ed", "F_ed",
    "tau", "saturated", "safe", "engage") + tuple(
    Entry(f"{m}_{n}", f"rx_{m}_{s}") for m in ("m1", "m2") for n, s in (("x", "x_meas"), ("xd", "xd_meas"),
                                                                         ("F_h", "F_h_used"))))
SP, SS, SI = SLAVE_PARAMS.at, SLAVE_STATE.at, SLAVE_INDEX.at
registry.ROLE_BLOCKS.update(master=(MASTER_PARAMS, MASTER_STATE, MASTER_INDEX),
                            slave=(SLAVE_PARAMS, SLAVE_STATE, SLAVE_INDEX))     # what every law's blocks extend


@dataclass(frozen=True)
class Law:
    """One scheme's side of one role: its tick kernel (master: `(p, s, coef, tm, ix, obs, tr,
    row, t, g, safe)`, slave: the same and `hold_now`), its blocks (the role's shared ones
    extended), `pack(cfg, node) -> {field: value}` for its own parameter fields, and (a
    master) `observer(cfg, node) -> (m, b, k)` of the force observer's model, None for the
    device's own apparent mass at home with no rendered impedance."""
    name: str
    role: str
    tick: Callable
    params: Block
    state: Block
    index: IndexTable
    pack: Callable = lambda cfg, node: {}
    observer: Callable | None = None


# --- before a law
@kernel
def node_begin(p, s, coef, tm, obs):
    """The arm terms (closed form; else filled before the kernel), then the steady-gain
    observer step on the state X with last tick's input (unless the recursive filter ran
    before the kernel) -> the force the law uses: the sensor's or the estimate."""
    if p[NP.closed] > 0.0:
        rr_terms(coef, obs[OBS.q:OBS.q + 2], obs[OBS.qd:OBS.qd + 2], tm)
    X = s[NS.X:NS.X + 8]
    if p[NP.obs_ext] == 0.0:
        a = p[NP.obs_A:NP.obs_A + 16]
        observer_update(X, a, p[NP.obs_b1], p[NP.obs_K:NP.obs_K + 8], s[NS.u_prev], s[NS.u_prev + 1],
                        obs[OBS.x], obs[OBS.x + 1], obs[OBS.xd], obs[OBS.xd + 1])      # eq. 43 (estimation/kalman.py)
    if p[NP.sensor] > 0.0:
        return obs[OBS.f], obs[OBS.f + 1]
    return X[6], X[7]


@kernel
def slave_begin(p, s, coef, tm, obs, hold_now):
    """The hold point (set when the slave went safe now, or at its first tick), then `node_begin`."""
    if hold_now:
        s[SS.hold], s[SS.hold + 1] = obs[OBS.x], obs[OBS.x + 1]
    return node_begin(p, s, coef, tm, obs)


@kernel
def desired_hand_force(p, ix, row):
    """r_i from the latest received forces (the desired hand force of eqs. 7, 8)."""
    fe, fo = ix[MI.s_F_e], ix[MI.o_F_h]
    return (p[MP.w_fe] * row[fe] + p[MP.w_fo] * row[fo],      # eq. 7, eq. 10 (master 1); eq. 8, eq. 11 (master 2)
            p[MP.w_fe] * row[fe + 1] + p[MP.w_fo] * row[fo + 1])


# --- after a law
@kernel
def write_sensed(row, obs, tr, has, c_xmeas, c_xdmeas, c_x, c_xd, c_f, c_fsens):
    """Both axes of the measured position and velocity, the true (simulation; else measured)
    position, velocity and force, and the force sensor, at the given columns of `row`."""
    for a in range(2):
        row[c_xmeas + a] = obs[OBS.x + a]
        row[c_xdmeas + a] = obs[OBS.xd + a]
        row[c_x + a] = tr[TRUTH.x + a] if has else obs[OBS.x + a]
        row[c_xd + a] = tr[TRUTH.xd + a] if has else obs[OBS.xd + a]
        row[c_f + a] = tr[TRUTH.f + a] if has else obs[OBS.f + a]
        row[c_fsens + a] = obs[OBS.f + a]


@kernel
def write_flags(row, c_sat, c_safe, c_engage, saturated, safe, g):
    row[c_sat] = 1.0 if saturated else 0.0
    row[c_safe] = 1.0 if safe else 0.0
    row[c_engage] = g


@kernel
def master_write(p, s, ix, obs, tr, row, t, g, safe, r0, r1, fc0, fc1, saturated, fu0, fu1):
    """A master's shared signals: time, what it sensed, the force used and estimated, the
    reference r, the desired position from the received positions, the command and flags."""
    row[ix[MI.t]] = t
    write_sensed(row, obs, tr, p[NP.truth] > 0.0, ix[MI.x_meas], ix[MI.xd_meas], ix[MI.x], ix[MI.xd],
                 ix[MI.F_h], ix[MI.F_h_sensor])
    xs, xo, wxs, wxo = ix[MI.s_x], ix[MI.o_x], p[MP.w_xs], p[MP.w_xo]
    for a in range(2):
        row[ix[MI.F_h_used] + a] = fu0 if a == 0 else fu1
        row[ix[MI.F_h_hat] + a] = s[NS.X + 6 + a]
        row[ix[MI.r] + a] = r0 if a == 0 else r1
        row[ix[MI.x_des] + a] = wxs * row[xs + a] + wxo * row[xo + a]       # eq. 5 (master 1); eq. 6 (master 2)
        row[ix[MI.F_cmd] + a] = fc0 if a == 0 else fc1
    write_flags(row, ix[MI.saturated], ix[MI.safe], ix[MI.engage], saturated, safe, g)


@kernel
def slave_write(p, s, ix, obs, tr, row, t, g, safe, t0, t1, saturated, fu0, fu1):
    """The slave's shared signals: time, what it sensed, the force used and estimated, the
    desired environment force from the received hand forces, the torques and flags."""
    row[ix[SI.t]] = t
    write_sensed(row, obs, tr, p[NP.truth] > 0.0, ix[SI.x_meas], ix[SI.xd_meas], ix[SI.x], ix[SI.xd],
                 ix[SI.F_e], ix[SI.F_e_sensor])
    al = p[SP.alpha]
    for a in range(2):
        row[ix[SI.F_e_used] + a] = fu0 if a == 0 else fu1
        row[ix[SI.F_e_hat] + a] = s[NS.X + 6 + a]
        row[ix[SI.F_ed] + a] = al * row[ix[SI.m1_F_h] + a] + (1.0 - al) * row[ix[SI.m2_F_h] + a]   # eq. 9
    row[ix[SI.tau]], row[ix[SI.tau] + 1] = t0, t1
    write_flags(row, ix[SI.saturated], ix[SI.safe], ix[SI.engage], saturated, safe, g)
