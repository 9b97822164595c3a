"""The engagement factor g in [0, 1]: 1 runs the teleoperation law in full, 0 the safe
behaviour. It moves linearly: down to 0 over `ramp_out` when a node goes safe, up to 1 over
`ramp_in` when it may run the law (after the start, after a safe episode). A ramp time of 0
jumps. Every run starts at g = 0: the first commands ramp in rather than jump."""

from __future__ import annotations


class Engagement:
    def __init__(self, ramp_in_s: float, ramp_out_s: float, Ts: float, g0: float = 0.0):
        self.up = 1.0 if ramp_in_s <= 0 else Ts / ramp_in_s       # per tick
        self.down = 1.0 if ramp_out_s <= 0 else Ts / ramp_out_s
        self.g = float(g0)

    def step(self, safe: bool) -> float:
        if safe:
            self.g = max(0.0, self.g - self.down)
        else:
            self.g = min(1.0, self.g + self.up)
        return self.g
