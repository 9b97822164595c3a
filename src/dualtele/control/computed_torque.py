"""Feedback linearisation: make the tip accelerate at `a` knowing the external force (eq. 1).

M(q) qdd + h = tau - J^T F_ext  with  tau = M J^-1 (a - Jdot qd) + h + J^T F_ext  gives xdd = a.
"""

from __future__ import annotations

import numpy as np

from dualtele.devices.arm import Terms, inv2


def computed_torque(t: Terms, a: np.ndarray, f_ext: np.ndarray) -> np.ndarray:
    """Joint torques (eqs. 12, 13, 21)."""
    return t.M @ (inv2(t.J) @ (a - t.Jdqd)) + t.h + t.J.T @ f_ext


def torque_to_tip_force(t: Terms, tau: np.ndarray) -> np.ndarray:
    """The Cartesian force whose J^T mapping is tau (what a haptic device is commanded)."""
    return inv2(t.J.T) @ tau
