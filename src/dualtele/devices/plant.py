"""Forward dynamics of an arm with a lumped tip load, integrated over one controller tick.

eq. 1 in joint space with the load attached at the tip:
    M(q) qdd + h(q, qd) = tau + J^T (f - M_load xdd),   xdd = J qdd + Jdot qd
so  (M + J^T M_load J) qdd = tau - h + J^T (f - M_load Jdot qd).
Semi-implicit Euler over `substeps` steps with the command held (zero-order hold).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dualtele.devices.arm import ArmModel, Terms, inv2


class PlantState(NamedTuple):
    q: np.ndarray
    qd: np.ndarray
    xdd: np.ndarray      # tip acceleration of the last substep
    f_tip: np.ndarray    # force the load put on the tip in the last substep (what a tip sensor reads)


def plant_step(arm: ArmModel, s: PlantState, t: Terms, task_force: np.ndarray | None,
               tau_joint: np.ndarray | None, load, rest, exo, dt: float,
               substeps: int) -> tuple[PlantState, Terms]:
    """Advance by dt from state `s` whose terms are `t`; returns the new state and its terms.

    The actuator command is a tip force (mapped by J^T at every substep) or joint torques."""
    h_dt = dt / substeps
    q, qd = s.q, s.qd
    xdd, f_tip = s.xdd, s.f_tip
    for _ in range(substeps):
        f, Ml = load.force(t.x, t.xd, rest, exo)
        JT = t.J.T
        tau = JT @ task_force if task_force is not None else tau_joint
        rhs = tau - t.h + JT @ (f - Ml @ t.Jdqd)
        qdd = inv2(t.M + JT @ Ml @ t.J) @ rhs
        xdd = t.J @ qdd + t.Jdqd
        f_tip = f - Ml @ xdd
        qd = qd + h_dt * qdd
        q = q + h_dt * qd
        t = arm.terms(q, qd)
    return PlantState(q, qd, xdd, f_tip), t
