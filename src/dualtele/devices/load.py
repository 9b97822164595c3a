"""What pushes on a robot's tip: the operator's hand (eq. 3) and the environment (eq. 2).

Each load is linear in the tip acceleration: force_on_robot = f(x, xd, t) - M_load @ xdd, so
its mass can be lumped into the forward dynamics (the hand moves with the stylus, the
environment with the slave). The dataclasses are the configured loads; `params()` packs one
into the flat vector (`LOAD_PARAMS`) that the compiled `load_force` reads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel

HAND, ATTACHED, WALL = 0.0, 1.0, 2.0
LOAD_PARAMS = Block("load params", (
    Field("kind", 1, "-", "HAND, ATTACHED or WALL"),
    Field("M", 1, "kg", "the load's mass"),
    Field("B", 1, "N s/m", "its damping"),
    Field("K", 1, "N/m", "its stiffness"),
    Field("x0", 2, "m", "ATTACHED: the spring's rest position"),
    Field("n", 2, "-", "WALL: the unit normal"),
    Field("p", 2, "m", "WALL: a point of the wall"),
))
LD = LOAD_PARAMS.at


@dataclass(frozen=True, slots=True)
class Hand:
    """eq. 3: F_h = F*(t) - M_h xdd - B_h xd - K_h (x - x_h0(t)); rest and F* come per tick."""
    M: float
    B: float
    K: float

    def params(self) -> np.ndarray:
        return _pack(HAND, self.M, self.B, self.K)


@dataclass(frozen=True, slots=True)
class AttachedEnvironment:
    """eq. 2, always in contact: F_e = M_e xdd + B_e xd + K_e (x - x_e0); pushes back with -F_e."""
    M: float
    B: float
    K: float
    x0: np.ndarray

    def params(self) -> np.ndarray:
        return _pack(ATTACHED, self.M, self.B, self.K, x0=self.x0)


@dataclass(frozen=True, slots=True)
class Wall:
    """A one-sided wall: eq. 2 along the normal while the tip penetrates, never pulling."""
    M: float
    B: float
    K: float
    normal: np.ndarray    # unit; penetration = normal . (x - point) > 0
    point: np.ndarray

    def params(self) -> np.ndarray:
        return _pack(WALL, self.M, self.B, self.K, n=self.normal, p=self.point)


def _pack(kind, M, B, K, x0=(0.0, 0.0), n=(0.0, 0.0), p=(0.0, 0.0)) -> np.ndarray:
    return LOAD_PARAMS.pack(kind=kind, M=M, B=B, K=K, x0=x0, n=n, p=p)


@kernel
def load_force(lp, x0, x1, v0, v1, rest0, rest1, exo0, exo1):
    """(f0, f1, m00, m01, m10, m11): the load's force on the tip is f - M_load @ xdd."""
    kind, M, B, K = lp[LD.kind], lp[LD.M], lp[LD.B], lp[LD.K]
    if kind == HAND:
        return exo0 - B * v0 - K * (x0 - rest0), exo1 - B * v1 - K * (x1 - rest1), M, 0.0, 0.0, M
    if kind == ATTACHED:
        return -(B * v0 + K * (x0 - lp[LD.x0])), -(B * v1 + K * (x1 - lp[LD.x0 + 1])), M, 0.0, 0.0, M
    n0, n1 = lp[LD.n], lp[LD.n + 1]
    pen = n0 * (x0 - lp[LD.p]) + n1 * (x1 - lp[LD.p + 1])
    if pen <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    fn = B * (n0 * v0 + n1 * v1) + K * pen
    if fn <= 0.0:    # leaving faster than the spring pushes: no sticking, no mass
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return -fn * n0, -fn * n1, M * (n0 * n0), M * (n0 * n1), M * (n1 * n0), M * (n1 * n1)
