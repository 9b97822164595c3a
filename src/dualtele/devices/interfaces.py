"""Hardware-shaped device interfaces. A real driver implements the same methods.

A master haptic device gives joint and tip observations and takes a Cartesian force command
(as haptic SDKs do); the slave robot gives observations plus its tip force sensor and takes
joint torques. `advance()` is how a runtime lets simulated time pass (a real device's is a
no-op: its time passes by itself).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np


class Observation(NamedTuple):
    q: np.ndarray          # (2,) rad, joint encoders
    qd: np.ndarray         # (2,) rad/s
    x: np.ndarray          # (2,) m, measured tip position relative to home (with sensor noise)
    xd: np.ndarray         # (2,) m/s, measured tip velocity (with sensor noise)
    force: np.ndarray      # (2,) N: master: hand force sensor (if fitted); slave: environment force F_e


class Truth(NamedTuple):
    """What only a simulation knows, for logging and metrics (never fed to a controller)."""
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    force: np.ndarray      # master: true F_h; slave: true F_e


class MasterDevice(Protocol):
    def observe(self) -> Observation: ...
    def command_force(self, f: np.ndarray) -> None: ...
    def advance(self) -> None: ...
    def truth(self) -> Truth | None: ...


class SlaveRobot(Protocol):
    def observe(self) -> Observation: ...
    def command_torque(self, tau: np.ndarray) -> None: ...
    def advance(self) -> None: ...
    def truth(self) -> Truth | None: ...
