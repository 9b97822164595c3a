"""Wave variables on every channel (Niemeyer & Slotine 1991, "Stable adaptive teleoperation",
IEEE J. Oceanic Eng. 16(1); 2004, "Telemanipulation with time delays", IJRR 23(9)), extended
to the dual-user three-port with dominance alpha. Per axis, a channel of wave impedance b
carries at each end the pair (force F, velocity xd) as the waves

    u = (F + b xd) / sqrt(2 b),   v = (F - b xd) / sqrt(2 b)          (NS eq. 1)

u travelling from the "master end" to the "far end", v back; F xd = (u^2 - v^2) / 2 is the
power into the channel at the master end, (v^2 - u^2) / 2 at the far end. A pure delay
u_far(t) = u(t - d), v(t) = v_far(t - d) keeps the line lossless whatever d: the energy in
it is the waves in flight, sum (u^2 + v^2) / 2 Ts >= 0. No end uses d.

Master end, impedance-matched (NS 2004, section 4: a damper b in series between the device
and the line's end absorbs every returning wave instead of reflecting it), velocity in, force
out, with v_in the received wave:
    F = (b xd + sqrt(2b) v_in) / 2   (the force opposing the hand),   u = sqrt(2b) xd / 2
Far end of the master-master line d3 at master 2, matched the same way:
    F = (b xd - sqrt(2b) u_in) / 2   (opposing),   v = -sqrt(2b) xd / 2
The series damper dissipates b (xd - xd_end)^2 >= 0. Matching matters in sampled time: an
unmatched end (F = b xd + sqrt(2b) v_in, u = sqrt(2b) xd + v_in) reflects the waves back, and
the force it holds over a tick (zero-order hold) books about 2 b Ts / m of a reflected
wave's energy more than the device received (m: device and hand), so waves bouncing between
two unmatched ends grow (measured: at 100 Hz with the paper's hands, every delay, b >= 1 N s/m
with the master-master line). Matched, a wave reaching a master is absorbed once.
Slave junction of the lines d1, d2 (weights w_1 = alpha, w_2 = 1 - alpha): the slave follows
x_w, v_w, the alpha-weighted velocities of the two far ends, with a PD force F_s; each line's
far end takes the force share w_i F_s:
    v_w = w_1 xd_1 + w_2 xd_2,   xd_i = (sqrt(2b) u_i - w_i F_s) / b,   x_w <- x_w + Ts v_w
    F_s = K (x_w - x_s) + B (v_w - xd_s),   v_i = sqrt(2/b) w_i F_s - u_i
one linear equation in v_w (solved below). sum_i (w_i F_s) xd_i = F_s v_w: the junction is
a lossless transformer, so the network of three lossless lines and one lossless junction is
passive; the slave's PD and arm are its termination.
"""

from __future__ import annotations

import math

from dualtele.jit import kernel


@kernel
def master_end(b, xd, v_in):
    """(F opposing the hand, u sent) at a matched master end of a line of impedance b (NS eq. 1)."""
    r = math.sqrt(2.0 * b)
    return 0.5 * (b * xd + r * v_in), 0.5 * r * xd


@kernel
def far_end(b, xd, u_in):
    """(F opposing the hand, v sent) at master 2's matched end of the master-master line."""
    r = math.sqrt(2.0 * b)
    return 0.5 * (b * xd - r * u_in), -0.5 * r * xd


@kernel
def junction_axis(b, w1, w2, u1, u2, K, B, Ts, x_w, x, xd):
    """One axis of the slave junction -> (v_w, x_w', F_s, v_1, v_2).

    With F_s = (B + K Ts) v_w + c, c = K (x_w - x) - B xd (x_w' = x_w + Ts v_w):
    v_w = (sqrt(2b) (w1 u1 + w2 u2) - (w1^2 + w2^2) c) / (b + (w1^2 + w2^2)(B + K Ts))."""
    r = math.sqrt(2.0 * b)
    ww = w1 * w1 + w2 * w2
    c = K * (x_w - x) - B * xd
    v_w = (r * (w1 * u1 + w2 * u2) - ww * c) / (b + ww * (B + K * Ts))
    f_s = (B + K * Ts) * v_w + c
    return v_w, x_w + Ts * v_w, f_s, (2.0 / r) * w1 * f_s - u1, (2.0 / r) * w2 * f_s - u2


@kernel
def power(out0, out1, in0, in1):
    """Power into a line at an end, from the wave sent (out) and the wave received (in):
    (|out|^2 - |in|^2) / 2 (both axes)."""
    return 0.5 * (out0 * out0 + out1 * out1 - in0 * in0 - in1 * in1)
