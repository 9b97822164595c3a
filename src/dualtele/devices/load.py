"""What pushes on a robot's tip: the operator's hand (eq. 3) and the environment (eq. 2).

Each load is linear in the tip acceleration: force_on_robot = f(x, xd, t) - M_load @ xdd, so
its mass can be lumped into the forward dynamics (the hand moves with the stylus, the
environment with the slave).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_I2 = np.eye(2)


@dataclass(frozen=True, slots=True)
class Hand:
    """eq. 3: F_h = F*(t) - M_h xdd - B_h xd - K_h (x - x_h0(t)); rest and F* come per tick."""
    M: float
    B: float
    K: float

    def force(self, x, xd, rest, exo):
        """(f, M_load): force on the device is f - M_load @ xdd."""
        return exo - self.B * xd - self.K * (x - rest), self.M * _I2


@dataclass(frozen=True, slots=True)
class AttachedEnvironment:
    """eq. 2, always in contact: F_e = M_e xdd + B_e xd + K_e (x - x_e0); pushes back with -F_e."""
    M: float
    B: float
    K: float
    x0: np.ndarray

    def force(self, x, xd, rest=None, exo=None):
        return -(self.B * xd + self.K * (x - self.x0)), self.M * _I2


@dataclass(frozen=True, slots=True)
class Wall:
    """A one-sided wall: eq. 2 along the normal while the tip penetrates, never pulling."""
    M: float
    B: float
    K: float
    normal: np.ndarray    # unit; penetration = normal . (x - point) > 0
    point: np.ndarray

    def force(self, x, xd, rest=None, exo=None):
        pen = float(self.normal @ (x - self.point))
        if pen <= 0.0:
            return np.zeros(2), np.zeros((2, 2))
        fn = self.B * float(self.normal @ xd) + self.K * pen
        if fn <= 0.0:    # leaving faster than the spring pushes: no sticking, no mass
            return np.zeros(2), np.zeros((2, 2))
        return -fn * self.normal, self.M * np.outer(self.normal, self.normal)
