"""The safe behaviours, blended with the teleoperation law by the engagement factor g.

Master: the reflected force enters the law as g r (it ramps to zero when the node goes safe),
and (1 - g) B_safe of damping is added to the tip force command: the operator feels a
damped, force-free device instead of stale or missing forces.

Slave: the commanded tip acceleration is g a_law + (1 - g) a_hold with
a_hold = -K_hold (x - x_hold) - B_hold xd, applied by the same computed torque (with the
measured environment force), so with g = 0 the tip obeys
xdd + B_hold xd + K_hold (x - x_hold) = 0: it stays where it was when it went safe.

Both commands are then limited like the law's own (force / torque limit) and the limiting is
counted by the node.
"""

from __future__ import annotations

import numpy as np


def master_safe_force(f_law: np.ndarray, xd: np.ndarray, g: float, damping: float) -> np.ndarray:
    if g >= 1.0:
        return f_law
    return f_law - (1.0 - g) * damping * xd


def slave_hold_acceleration(x: np.ndarray, xd: np.ndarray, x_hold: np.ndarray,
                            stiffness: float, damping: float) -> np.ndarray:
    return -stiffness * (x - x_hold) - damping * xd


def blend(g: float, a_law: np.ndarray, a_safe: np.ndarray) -> np.ndarray:
    return g * a_law + (1.0 - g) * a_safe


def limit_norm(f: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """Scale a Cartesian force down to |f| <= limit (direction kept)."""
    n = float(np.hypot(f[0], f[1]))
    if n > limit:
        return f * (limit / n), True
    return f, False


def limit_max(tau: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """Scale joint torques down to max |tau_i| <= limit (direction kept)."""
    m = float(np.max(np.abs(tau)))
    if m > limit:
        return tau * (limit / m), True
    return tau, False
