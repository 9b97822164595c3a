"""The engagement factor g in [0, 1]: 1 runs the teleoperation law in full, 0 the safe
behaviour. It moves linearly: down to 0 over `ramp_out` when a node goes safe, up to 1 over
`ramp_in` when it may run the law (after the start, after a safe episode). A ramp time of 0
jumps. Every run starts at g = 0: the first commands ramp in rather than jump."""

from __future__ import annotations

import numpy as np

from dualtele.safety.state import GF, engage


class Engagement:
    """The factor's state (safety/state.py GUARD_FLOATS, stepped by the compiled `engage` the node step runs)."""

    def __init__(self, ramp_in_s: float, ramp_out_s: float, Ts: float, g0: float = 0.0):
        self.gf = np.zeros(4)
        self.gf[GF.up] = 1.0 if ramp_in_s <= 0 else Ts / ramp_in_s       # per tick
        self.gf[GF.down] = 1.0 if ramp_out_s <= 0 else Ts / ramp_out_s
        self.gf[GF.g] = float(g0)

    @property
    def up(self) -> float:
        return float(self.gf[GF.up])

    @property
    def down(self) -> float:
        return float(self.gf[GF.down])

    @property
    def g(self) -> float:
        return float(self.gf[GF.g])

    def step(self, safe: bool) -> float:
        return float(engage(self.gf, safe))
