"""Planar RR arm model built in Pinocchio, and its task-space terms (eq. 1).

`ArmModel` is frozen parameters plus one scratch `pin.Data`; `terms(q, qd)` is a pure
function of its arguments. Positions are measured from the home pose's tip position.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from dualtele.config import Arm

GRAVITY = 9.81  # m/s^2


class Terms(NamedTuple):
    """Task-space quantities at one state: tip position/velocity (from home), J, Jdot qd, M, h."""
    x: np.ndarray       # (2,) m, relative to the home tip position
    xd: np.ndarray      # (2,) m/s
    J: np.ndarray       # (2, 2) tip Jacobian (LOCAL_WORLD_ALIGNED, linear x/y rows)
    Jdqd: np.ndarray    # (2,) m/s^2: Jdot qd
    M: np.ndarray       # (2, 2) joint-space mass matrix (with rotor inertias)
    h: np.ndarray       # (2,) Coriolis + centrifugal + gravity torques


class ArmModel:
    """A planar revolute-revolute arm (both joints about z, links along their frames' x)."""

    def __init__(self, arm: Arm):
        self.params = arm
        l1, l2 = arm.link_lengths
        m1, m2 = arm.link_masses
        i1, i2 = arm.link_inertias
        c1, c2 = arm.com_fraction
        model = pin.Model()
        model.name = "rr_arm"
        j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
        model.appendBodyToJoint(j1, _inertia(m1, c1 * l1, i1), pin.SE3.Identity())
        j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([l1, 0.0, 0.0])), "joint2")
        model.appendBodyToJoint(j2, _inertia(m2, c2 * l2, i2), pin.SE3.Identity())
        self.tip = model.addFrame(
            pin.Frame("tip", j2, 0, pin.SE3(np.eye(3), np.array([l2, 0.0, 0.0])), pin.FrameType.OP_FRAME))
        model.armature = np.array(arm.rotor_inertias, dtype=float)
        model.gravity.linear = np.array([0.0, -GRAVITY, 0.0]) if arm.gravity else np.zeros(3)
        self.model = model
        self.data = model.createData()
        self.q_home = np.array(arm.home, dtype=float)
        self._zero = np.zeros(2)
        self.tip_home = self.position(self.q_home)

    def position(self, q: np.ndarray) -> np.ndarray:
        """Absolute tip position (x, y) in the base frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tip].translation[:2].copy()

    def terms(self, q: np.ndarray, qd: np.ndarray) -> Terms:
        m, d, tip = self.model, self.data, self.tip
        pin.forwardKinematics(m, d, q, qd, self._zero)      # placements, velocities, a = Jdot qd
        pin.computeJointJacobians(m, d, q)
        pin.crba(m, d, q)                                    # includes model.armature (rotors)
        pin.nonLinearEffects(m, d, q, qd)
        pin.updateFramePlacement(m, d, tip)
        J = pin.getFrameJacobian(m, d, tip, pin.LOCAL_WORLD_ALIGNED)[:2].copy()
        Jdqd = pin.getFrameClassicalAcceleration(m, d, tip, pin.LOCAL_WORLD_ALIGNED).linear[:2].copy()
        x = d.oMf[tip].translation[:2] - self.tip_home
        return Terms(x, J @ qd, J, Jdqd, d.M.copy(), d.nle.copy())

    def task_inertia(self, q: np.ndarray) -> np.ndarray:
        """Lambda = (J M^-1 J^T)^-1: the arm's apparent mass at the tip."""
        t = self.terms(q, self._zero)
        return np.linalg.inv(t.J @ np.linalg.solve(t.M, t.J.T))

    def inverse_kinematics(self, p_rel: np.ndarray) -> np.ndarray:
        """Joint angles for a tip position relative to home, on the home pose's elbow branch."""
        l1, l2 = self.params.link_lengths
        p = self.tip_home + np.asarray(p_rel, float)
        c2 = (p @ p - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        if abs(c2) > 1:
            raise ValueError(f"position {p_rel} is out of reach")
        q2 = np.sign(np.sin(self.q_home[1]) or 1.0) * np.arccos(c2)
        q1 = np.arctan2(p[1], p[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
        return np.array([q1, q2])


def _inertia(mass: float, com_x: float, izz: float) -> pin.Inertia:
    # a slender planar link: only the z inertia matters for motion in the plane
    return pin.Inertia(mass, np.array([com_x, 0.0, 0.0]), np.diag([izz, izz, izz]))
