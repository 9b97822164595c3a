"""Time-domain passivity (TDPA) on every channel of the direct scheme: the energy-split
variant with the input energies transmitted (Ryu, Artigas & Preusche 2010, "A passive
bilateral control scheme for a teleoperator with time-varying communication delay",
Mechatronics 20(7); Artigas, Ryu, Preusche & Hirzinger 2011, "Network representation and
passivity of delayed teleoperation systems", IROS; the passivity observer and controller of
Hannaford & Ryu 2002, IEEE TRA 18(1), and Ryu, Kwon & Hannaford 2004, IEEE TRA 20(2)).

Each channel is a two-port between its two ends. At an end, with effort f and flow v its port
variables and P = f . v the power into the channel (sign per end below), per tick Ts:
    E_in(n)  = E_in(n-1)  + Ts max(P, 0),   E_out(n) = E_out(n-1) + Ts max(-P, 0)
E_in is sent to the other end with every message. The passivity observer of an end compares
what it has let out with what the other end has put in, as last received:
    W(n) = E_in^remote(n - k) - E_out(n),   k the (unknown, unused) delay in ticks
and the passivity controller keeps W(n) >= 0 by dissipating exactly the excess this tick:
    impedance type (the end outputs a force, v measured):   f' = f + beta v,
        beta = -W / (Ts |v|^2)  when W < 0, else 0;
    admittance type (the end outputs a velocity, f measured): v' = v - gamma f,
        gamma = -W / (Ts |f|^2) when W < 0, else 0;
the energy dissipated, Ts beta |v|^2 (or Ts gamma |f|^2), is accumulated in E_pc. Then
E_in^a(n) + E_in^b(n) - E_out^a(n) - E_out^b(n) >= W^a(n) + W^b(n) >= 0 at every n, because
E_in only grows: the channel's energy balance stays non-negative whatever the delay, its
jitter or losses. No round-trip estimate is needed: the delay enters only through the age
of the received E_in, never as a number.

Ports of the dual-user direct scheme (w_1 = alpha, w_2 = 1 - alpha):
    d_i, master end (impedance): f = w_i F_e^{d_i}, v = xd_mi, P = f . v
    d_i, slave end (admittance): f = w_i F_e, v = xd_mi^{d_i} (the velocity command), P = -f . v
    d3, each master end (impedance): f = the other operator's weighted force, v = xd_m, P = f . v
At a master the forces of both channels add, so both controllers' dampers do; the device
limit scales the whole command, and the energies are booked with the force actually applied.
"""

from __future__ import annotations

from dualtele.jit import kernel


@kernel
def impedance_pc(f0, f1, v0, v1, e_in_remote, e_out, Ts, on):
    """Passivity controller of an end that outputs a force: (f0', f1', beta)."""
    p = f0 * v0 + f1 * v1
    w = e_in_remote - e_out - (Ts * -p if p < 0.0 else 0.0)
    vv = v0 * v0 + v1 * v1
    if on and w < 0.0 and vv > 0.0:
        beta = -w / (Ts * vv)
        return f0 + beta * v0, f1 + beta * v1, beta
    return f0, f1, 0.0


@kernel
def admittance_pc(f0, f1, v0, v1, e_in_remote, e_out, Ts, on):
    """Passivity controller of an end that outputs a velocity: (v0', v1', gamma)."""
    p = -(f0 * v0 + f1 * v1)
    w = e_in_remote - e_out - (Ts * -p if p < 0.0 else 0.0)
    ff = f0 * f0 + f1 * f1
    if on and w < 0.0 and ff > 0.0:
        gamma = -w / (Ts * ff)
        return v0 - gamma * f0, v1 - gamma * f1, gamma
    return v0, v1, 0.0


@kernel
def book(p, Ts, e):
    """Add this tick's power p into the channel to an end's energies e = [E_in, E_out]."""
    if p > 0.0:
        e[0] += Ts * p
    else:
        e[1] -= Ts * p
