"""The workspace mapping between a haptic device's 3-D frame and the task plane (x, y).

Positions and velocities go to the task plane per task axis i,

    x_i = sign_i scale_i (p[a_i] - offset_i),    xd_i = sign_i scale_i v[a_i],

and the master law's task force comes back along the same axes, scaled by `force_scale`,

    f[a_i] = force_scale sign_i F_i,

while the third (out-of-plane) axis is held by a virtual fixture, a spring-damper to
`plane_position`:  f[plane] = -k (p[plane] - p0) - b v[plane].  All SI (m, m/s, N). With
force_scale = scale the mapping preserves power (F . xd = f . v); other values scale the force
the hand feels (the device model in the task frame absorbs either: devices/model.py).
Pure functions over the frozen `MapParams`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualtele.config.devices import AXIS_INDEX


@dataclass(frozen=True)
class MapParams:
    axes: tuple[int, int]          # device axis index of task x, task y
    plane: int                     # device axis index out of the plane
    gain: np.ndarray               # (2,) sign * scale
    sign: np.ndarray               # (2,)
    offset: np.ndarray             # (2,) m, device frame along axes
    force_scale: float
    plane_position: float          # m
    k_plane: float                 # N/m
    b_plane: float                 # N s/m

    @classmethod
    def from_config(cls, dev) -> "MapParams":
        m = dev.mapping
        sign = np.array(m.sign, float)
        return cls((AXIS_INDEX[m.axes[0]], AXIS_INDEX[m.axes[1]]), AXIS_INDEX[m.plane_axis],
                   sign * np.array(m.scale, float), sign, np.array(m.offset, float), float(dev.force_scale),
                   float(m.plane_position), float(m.plane_stiffness), float(m.plane_damping))


def to_task(mp: MapParams, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Task-plane position (2,) m and velocity (2,) m/s of a device sample."""
    a = list(mp.axes)
    return mp.gain * (pos[a] - mp.offset), mp.gain * vel[a]


def to_device(mp: MapParams, pos_task: np.ndarray) -> np.ndarray:
    """The device position (along the mapped axes; plane axis at the fixture) of a task point."""
    p = np.zeros(3)
    p[list(mp.axes)] = pos_task / mp.gain + mp.offset
    p[mp.plane] = mp.plane_position
    return p


def fixture_force(mp: MapParams, pos: np.ndarray, vel: np.ndarray) -> float:
    """The virtual fixture's force along the out-of-plane axis [N]."""
    return -mp.k_plane * (pos[mp.plane] - mp.plane_position) - mp.b_plane * vel[mp.plane]


def device_force(mp: MapParams, f_task: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """The device-frame force (3,) N for a task force (2,) N at the device state (pos, vel)."""
    f = np.zeros(3)
    f[list(mp.axes)] = mp.force_scale * mp.sign * f_task
    f[mp.plane] = fixture_force(mp, pos, vel)
    return f
