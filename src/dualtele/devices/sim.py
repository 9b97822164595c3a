"""Simulated master devices (device + operator hand) and slave robot (arm + environment).

They implement `MasterDevice` / `SlaveRobot`. Each owns its physics state and advances it by
one controller tick (with physics substeps) when the runtime calls `advance()`. The
operator's intent (x_h0(t), F*(t)) is sampled on the tick grid once, at start-up.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualtele.config import Environment, Master, Slave, Timing
from dualtele.devices.arm import ArmModel
from dualtele.devices.interfaces import Observation, Truth
from dualtele.devices.load import AttachedEnvironment, Hand, Wall
from dualtele.devices.plant import PlantState, plant_step
from dualtele.devices.profiles import sample_axes


class _SimArm:
    def __init__(self, arm_cfg, noise, timing: Timing, rng: np.random.Generator):
        self.arm = ArmModel(arm_cfg)
        self.noise = noise
        self.Ts = timing.Ts
        self.substeps = timing.substeps
        self.rng = rng
        z = np.zeros(2)
        self.state = PlantState(self.arm.q_home.copy(), z.copy(), z.copy(), z.copy())
        self.terms = self.arm.terms(self.state.q, self.state.qd)   # kept at the current state
        self.k = 0

    def _obs(self, force: np.ndarray) -> Observation:
        s, t = self.state, self.terms
        n = self.noise
        x, xd, f = t.x, t.xd, force
        if n.position or n.velocity or n.force:
            r = self.rng.standard_normal(6)
            x = x + n.position * r[0:2]
            xd = xd + n.velocity * r[2:4]
            f = f + n.force * r[4:6]
        return Observation(s.q, s.qd, x, xd, f)

    def _truth(self, force: np.ndarray) -> Truth:
        return Truth(self.terms.x, self.terms.xd, self.state.xdd, force)


class SimMasterDevice(_SimArm):
    """A small 2-link haptic device held by a simulated operator (eq. 3, hand mass lumped)."""

    def __init__(self, cfg: Master, timing: Timing, rng: np.random.Generator, base_dir: Path | None = None):
        super().__init__(cfg.device, cfg.noise, timing, rng)
        op = cfg.operator
        self.hand = Hand(op.M_h, op.B_h, op.K_h)
        ts = np.arange(timing.n_ticks + 1) * timing.Ts
        self.rest = sample_axes(op.rest, ts, base_dir)
        self.exo = sample_axes(op.force, ts, base_dir)
        self.limit = cfg.force_limit
        self.cmd = np.zeros(2)

    def observe(self) -> Observation:
        return self._obs(self.state.f_tip)       # a hand-force sensor between hand and stylus

    def command_force(self, f: np.ndarray) -> None:
        self.cmd = np.asarray(f, dtype=float)

    def advance(self) -> None:
        k = min(self.k, len(self.rest) - 1)
        self.state, self.terms = plant_step(self.arm, self.state, self.terms, self.cmd, None, self.hand,
                                            self.rest[k], self.exo[k], self.Ts, self.substeps)
        self.k += 1

    def truth(self) -> Truth:
        return self._truth(self.state.f_tip)


def make_environment(env: Environment):
    if env.kind == "attached":
        return AttachedEnvironment(env.M_e, env.B_e, env.K_e, np.array(env.x_e0))
    return Wall(env.M_e, env.B_e, env.K_e, np.array(env.wall_normal), np.array(env.wall_position))


class SimSlaveRobot(_SimArm):
    """The RR slave arm touching the simulated environment (eq. 2, environment mass lumped)."""

    def __init__(self, cfg: Slave, env: Environment, timing: Timing, rng: np.random.Generator):
        super().__init__(cfg.arm, cfg.noise, timing, rng)
        self.env = make_environment(env)
        self.tau = np.zeros(2)

    def observe(self) -> Observation:
        return self._obs(-self.state.f_tip)      # F_e: the force the slave exerts on the environment

    def command_torque(self, tau: np.ndarray) -> None:
        self.tau = np.asarray(tau, dtype=float)

    def advance(self) -> None:
        self.state, self.terms = plant_step(self.arm, self.state, self.terms, None, self.tau, self.env,
                                            None, None, self.Ts, self.substeps)
        self.k += 1

    def truth(self) -> Truth:
        return self._truth(-self.state.f_tip)
