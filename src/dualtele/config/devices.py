"""A master's `device:` block: the simulated planar arm (every `Arm` field, as before) and the
driver that stands in for it.

`driver: sim` (the default) keeps the simulated device; `pointer` and `replay` keep it too and
replace the scripted operator (config/operators.py). Every other driver is a haptic device
(`fake`: the in-memory one of the tests) read through the workspace `mapping`, limited by
`safety` and linearised by the task-space `model` (devices/hardware.py, docs/devices.md). Units
are SI; device-frame quantities are in the driver's documented frame.
"""

from __future__ import annotations

import difflib
from typing import Annotated, Literal

from pydantic import Field, StrictFloat, field_validator, model_validator

from dualtele.config.base import Q, Strict, Vec2
from dualtele.config.operators import Pointer, Replay

DRIVER_NAMES = ("sim", "fake", "touch", "forcedimension", "inverse3", "pointer", "replay")
DriverName = Literal["sim", "fake", "touch", "forcedimension", "inverse3", "pointer", "replay"]
Axis = Literal["x", "y", "z"]
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
Vec3 = Annotated[tuple[StrictFloat, StrictFloat, StrictFloat], Field(strict=False, description="[x, y, z]")]


class Mapping(Strict):
    """Device frame (3-D) <-> task plane (x, y): x_i = sign_i scale_i (p[axes_i] - offset_i)."""
    axes: tuple[Axis, Axis] = Field(("x", "y"), strict=False, description="the device axis of task x and of task y [-]")
    sign: Vec2 = Q((1.0, 1.0), "-", "+1 or -1 per task axis")
    scale: Vec2 = Q((1.0, 1.0), "-", "task metres per device metre, per task axis", strict=False)
    offset: Vec2 = Q((0.0, 0.0), "m", "device position (along axes) that is the task home")
    plane_axis: Axis = Q("z", "-", "the device axis out of the task plane, held by the virtual fixture")
    plane_position: float = Q(0.0, "m", "where the fixture holds the out-of-plane axis (device frame)")
    plane_stiffness: float = Q(200.0, "N/m", "virtual-fixture spring on the out-of-plane axis", ge=0, le=1e5)
    plane_damping: float = Q(2.0, "N s/m", "virtual-fixture damper on the out-of-plane axis", ge=0, le=1e3)

    @field_validator("sign")
    @classmethod
    def _unit_sign(cls, v):
        if any(s not in (1.0, -1.0) for s in v):
            raise ValueError("each sign must be +1 or -1")
        return v

    @field_validator("scale")
    @classmethod
    def _positive(cls, v):
        if min(v) <= 0:
            raise ValueError("each scale must be > 0")
        return v

    @model_validator(mode="after")
    def _distinct(self) -> "Mapping":
        used = (self.axes[0], self.axes[1], self.plane_axis)
        if len(set(used)) != 3:
            raise ValueError(f"axes {list(self.axes)} and plane_axis {self.plane_axis!r} must name three different "
                             f"device axes (x, y, z once each)")
        return self


class TaskModel(Strict):
    """The device as the law's feedback linearisation sees it, in the task plane:
    M xdd + B xd = F_cmd + F_h per axis (docs/devices.md, "The device model")."""
    M: Vec2 = Q(..., "kg", "task-space inertia per axis (identify it: docs/devices.md)")
    B: Vec2 = Q((0.0, 0.0), "N s/m", "task-space viscous damping per axis")

    @field_validator("M")
    @classmethod
    def _mass(cls, v):
        if min(v) <= 0:
            raise ValueError("each inertia must be > 0")
        return v

    @field_validator("B")
    @classmethod
    def _damp(cls, v):
        if min(v) < 0:
            raise ValueError("each damping must be >= 0")
        return v


class DeviceSafety(Strict):
    """The vendor-independent limits between the law and a haptic driver (devices/limits.py)."""
    slew: float = Q(200.0, "N/s", "largest rate of change of the commanded force", gt=0, le=1e6)
    ramp_in: float = Q(0.5, "s", "the force limit grows linearly from 0 over this after enable", ge=0, le=60)
    watchdog: float = Q(0.05, "s", "no fresh command within this: zero force (the device's own watchdog where it "
                        "has one)", gt=0, le=10)
    deadman: int | None = Q(None, "-", "bit of the device's button mask that must be held for force output "
                            "(None: no deadman)", ge=0, le=31)
    wall_margin: float = Q(0.01, "m", "soft walls start this far inside the device's workspace edge", ge=0, le=1)
    wall_stiffness: float = Q(200.0, "N/m", "soft-wall spring (0: no walls)", ge=0, le=1e5)


class FakeCfg(Strict):
    """The in-memory test device (devices/fake.py): a 3-D point mass on a servo clock, held by
    a simulated hand (a mass that moves with it and a spring-damper to a sinusoidal set-point,
    as the simulated operator of eq. 3), so that it moves by itself."""
    mass: float = Q(0.05, "kg", "the device's own moving mass (what `model.M` should say)", gt=0)
    damping: float = Q(0.1, "N s/m", "the device's own viscous damping (what `model.B` should say)", ge=0)
    rate_hz: float = Q(1000.0, "Hz", "servo rate (fresh samples per second)", gt=0, le=100_000)
    continuous_force: float = Q(3.0, "N", "continuous-force limit the device reports", gt=0)
    peak_force: float = Q(8.0, "N", gt=0)
    half_range: Vec3 = Q((0.08, 0.06, 0.05), "m", "workspace half-extent per axis, centred on 0")
    hw_watchdog: bool = Q(True, "-", "the fake firmware has a command watchdog")
    hand_mass: float = Q(2.0, "kg", "simulated hand mass (0: nobody holds it)", ge=0)
    hand_stiffness: float = Q(100.0, "N/m", "simulated hand spring to its set-point", ge=0)
    hand_damping: float = Q(20.0, "N s/m", ge=0)
    hand_amplitude: Vec3 = Q((0.01, 0.0, 0.0), "m", "set-point amplitude per axis (0: still)")
    hand_frequency: float = Q(0.5, "Hz", "set-point frequency", ge=0, le=50)
    serial: str = Q("FAKE-0", "-", "serial number it reports (`select` matches it)")


class TouchCfg(Strict):
    """3D Systems Touch / Phantom Omni settings (devices/touch.py)."""


class ForceDimensionCfg(Strict):
    """Force Dimension omega / sigma / delta settings (devices/forcedimension.py)."""


class Inverse3Cfg(Strict):
    """Haply Inverse3 settings (devices/drivers/inverse3.py)."""
    ports: list[str] | None = Q(None, "-", "serial ports to look among for `select` (None: the SDK's "
                                "detect_inverse3s())")
    timeout: float = Q(0.05, "s", "read timeout of one exchange (a reply takes well under 1 ms; an exchange "
                       "that waits it out counts as a lost sample)", gt=0, le=2)


WALL_CLOCK = ("touch", "forcedimension", "inverse3", "pointer")
HAPTIC = ("fake", "touch", "forcedimension", "inverse3")


class DeviceFields(Strict):
    """The driver fields of a master's `device:` block (mixed into its Arm block)."""
    driver: DriverName = Q("sim", "-", "sim: the simulated planar device; fake: the in-memory test device; touch, "
                           "forcedimension, inverse3: a haptic device (docs/devices.md); pointer, replay: the "
                           "simulated device steered by a live or recorded operator")
    select: str | None = Q(None, "-", "which device: serial number, name or serial port (None: the first found; "
                           "a number is taken as its digits, e.g. a serial 11002)")
    mapping: Mapping = Field(default_factory=Mapping, description="device frame <-> task plane")
    force_scale: float = Q(1.0, "-", "device force per task force (both N)", gt=0, le=100)
    continuous_force: float | None = Q(None, "N", "continuous-force limit (None: the device's own; never above it)",
                                       gt=0)
    model: TaskModel | None = Field(None, description="task-space model the master law linearises with "
                                                      "(required with a haptic driver)")
    safety: DeviceSafety = Field(default_factory=DeviceSafety, description="force-output limits of a haptic driver")
    fake: FakeCfg = Field(default_factory=FakeCfg, description="driver fake")
    touch: TouchCfg = Field(default_factory=TouchCfg, description="driver touch")
    forcedimension: ForceDimensionCfg = Field(default_factory=ForceDimensionCfg, description="driver forcedimension")
    inverse3: Inverse3Cfg = Field(default_factory=Inverse3Cfg, description="driver inverse3")
    pointer: Pointer = Field(default_factory=Pointer, description="driver pointer: a live operator's page "
                                                                  "(docs/operators.md)")
    replay: Replay | None = Field(None, description="driver replay: the recording it plays (docs/operators.md)")

    @field_validator("select", mode="before")
    @classmethod
    def _select_digits(cls, v):
        """A serial number given bare (`--set m1.device.select=11002`, YAML `select: 11002`) is
        its digits: the strict schema would refuse an int where a name is expected."""
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v

    @field_validator("driver", mode="before")
    @classmethod
    def _known_driver(cls, v):
        if isinstance(v, str) and v not in DRIVER_NAMES:
            near = difflib.get_close_matches(v.lower(), DRIVER_NAMES, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ValueError(f"unknown driver {v!r}{hint}; the drivers are {', '.join(DRIVER_NAMES)} "
                             f"(`dualtele devices` lists them)")
        return v

    @model_validator(mode="after")
    def _replay_named(self):
        if self.driver == "replay" and self.replay is None:
            raise ValueError("driver replay needs a `replay` block naming the recording (replay.run: a run folder)")
        return self

    @model_validator(mode="after")
    def _needs_model(self):
        if self.driver in HAPTIC and self.model is None:
            raise ValueError(f"driver {self.driver!r} needs `model` (the task-space M [kg] and B [N s/m] per axis the "
                             f"master law linearises with; docs/devices.md says how to identify them)")
        return self

    @property
    def haptic(self) -> bool:
        return self.driver in HAPTIC
