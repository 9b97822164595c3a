"""Hardware-shaped device interfaces. A real driver implements the same methods.

A master haptic device gives joint and tip observations and takes a Cartesian force command
(as haptic SDKs do); the slave robot gives observations plus its tip force sensor and takes
joint torques. `advance()` is how a runtime lets simulated time pass (a real device's is a
no-op: its time passes by itself).

`enable()` is called once before the first command (a driver powers its amplifiers, releases
its brakes); `disable()` once at the end of every run, after its stop ramp has brought the
command to zero, and also after a failure: a driver zeroes its command, then removes power
or engages its brakes, and ignores later commands. `disable()` must be safe to call twice.

Observations are one flat float64 vector (`OBS_*`): joint angles q (2, rad), joint rates qd
(2, rad/s), measured tip position from home x (2, m) and velocity xd (2, m/s), and the force
sensor (2, N: the hand force on a master, the environment force F_e on the slave). `truth()`
(simulation only, for records and metrics, never fed to a controller) is x, xd, xdd and the
true force (`TRUTH_*`), or None for a real device.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

OBS_Q, OBS_QD, OBS_X, OBS_XD, OBS_F = 0, 2, 4, 6, 8
N_OBS = 10
TRUTH_X, TRUTH_XD, TRUTH_XDD, TRUTH_F = 0, 2, 4, 6
N_TRUTH = 8


class MasterDevice(Protocol):
    def observe(self) -> np.ndarray: ...
    def command_force(self, f: np.ndarray) -> None: ...
    def advance(self) -> None: ...
    def truth(self) -> np.ndarray | None: ...
    def enable(self) -> None: ...
    def disable(self) -> None: ...


class SlaveRobot(Protocol):
    def observe(self) -> np.ndarray: ...
    def command_torque(self, tau: np.ndarray) -> None: ...
    def advance(self) -> None: ...
    def truth(self) -> np.ndarray | None: ...
    def enable(self) -> None: ...
    def disable(self) -> None: ...
