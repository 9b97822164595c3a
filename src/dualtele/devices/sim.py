"""Simulated master devices (device + operator hand) and slave robot (arm + environment).

They implement `MasterDevice` / `SlaveRobot`. Each owns its physics state and advances it by
one controller tick (with physics substeps) when the runtime calls `advance()`, then reads
its sensors at the new state, so `observe()` only hands out the latest reading. The
operator's intent (x_h0(t), F*(t)) is sampled on the tick grid a block of ticks at a time; sensor
noise is drawn in blocks from the device's own random stream (the same numbers as one draw
a tick). Physics and sensing are the compiled kernels of devices/plant.py, with the arm's
closed-form terms (devices/rr.py) where they reproduce Pinocchio, else Pinocchio's own.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from dualtele.config import Environment, Master, Slave, Timing
from dualtele.devices import plant, rr
from dualtele.devices.arm import ArmModel
from dualtele.devices.interfaces import N_OBS, N_TRUTH
from dualtele.devices.load import AttachedEnvironment, Hand, Wall
from dualtele.devices.profiles import IntentBlocks

NOISE_BLOCK = 4096          # sensor-noise rows drawn at a time


def arm_terms(arm_cfg) -> tuple[ArmModel, np.ndarray | None]:
    """The Pinocchio model of an arm and its closed-form coefficients (None: use Pinocchio),
    as the config's `dynamics` asks. A master device block with a haptic driver gives its
    task-space model instead (devices/model.py; its terms are evaluated per tick like
    Pinocchio's, so coefficients are None)."""
    if getattr(arm_cfg, "haptic", False):
        from dualtele.devices.model import TaskSpaceArm
        return TaskSpaceArm(arm_cfg.model), None
    arm = arm_model(arm_cfg)
    if arm_cfg.dynamics != "auto":
        return arm, None
    c = _derived(arm_cfg, arm)
    return arm, (None if c is None else c.copy())


_DERIVED: dict = {}
_MODELS = threading.local()


def arm_model(arm_cfg) -> ArmModel:
    """The Pinocchio model of an arm configuration, built once per thread (an ArmModel is
    frozen parameters and one scratch `pin.Data`, which a thread's sequential calls may share
    but two threads must not)."""
    models = _MODELS.__dict__.setdefault("by_cfg", {})
    if arm_cfg not in models:
        models[arm_cfg] = ArmModel(arm_cfg)
    return models[arm_cfg]


def _derived(arm_cfg, arm: ArmModel) -> np.ndarray | None:
    """rr.derive once per arm configuration in a process (a device and its node share one)."""
    if arm_cfg not in _DERIVED:
        _DERIVED[arm_cfg] = rr.derive(arm)
    return _DERIVED[arm_cfg]


class _SimArm:
    def __init__(self, arm_cfg, noise, timing: Timing, rng: np.random.Generator, load_params: np.ndarray,
                 sign: float, force_cmd: bool):
        self.arm, self.coef = arm_terms(arm_cfg)
        self.rng = rng
        self.noisy = bool(noise.position or noise.velocity or noise.force)
        dp = np.zeros(plant.DEVICE_PARAMS.size)
        dp[plant.DP.closed] = self.coef is not None
        dp[plant.DP.force_cmd] = force_cmd
        dp[plant.DP.dt], dp[plant.DP.substeps], dp[plant.DP.sign] = timing.Ts, timing.substeps, sign
        dp[plant.DP.n_pos], dp[plant.DP.n_vel], dp[plant.DP.n_f] = noise.position, noise.velocity, noise.force
        self.dp, self.lp = dp, load_params
        self.st = plant.PLANT_STATE.zeros()
        self.st[plant.PS.q:plant.PS.q + 2] = self.arm.q_home
        self.tm = np.zeros(rr.N_TERMS)
        self._terms()
        self.cmd = np.zeros(2)
        self.obs = np.zeros(N_OBS)
        self.tr = np.zeros(N_TRUTH)
        # blocks of at most the rows a run uses (the init reading and one per tick): the same
        # numbers as larger blocks, the generator filling them in order
        self._block = min(NOISE_BLOCK, timing.n_ticks + 2)
        self._noise = np.zeros((1, 6))
        self._j = 1
        self.k = 0
        self.intent: IntentBlocks | None = None    # a master's operator; the slave has none
        self.rest = self.exo = np.zeros((1, 2))
        self.enabled = True        # a simulated device is powered from the start; disable() latches off
        self.refused = 0           # commands that came after disable() (ignored)
        plant.sense(self.dp, self.st, self.tm, self._draw(), self.obs, self.tr)

    def _terms(self) -> None:
        q, qd = self.st[plant.PS.q:plant.PS.q + 2], self.st[plant.PS.qd:plant.PS.qd + 2]
        if self.coef is not None:
            rr.rr_terms(self.coef, q, qd, self.tm)
        else:
            rr.pinocchio_terms(self.arm, q, qd, self.tm)

    def _draw(self) -> np.ndarray:
        if not self.noisy:
            return self._noise[0]                 # zeros
        if self._j == len(self._noise):
            self._noise = self.rng.standard_normal((self._block, 6))
            self._j = 0
        row = self._noise[self._j]
        self._j += 1
        return row

    def noise_rows(self, n: int) -> np.ndarray:
        """The noise rows `advance` would use at its next n calls: the rest of the current
        block, then further blocks of the stream (a noise-free device: one row of zeros). This
        draws those blocks from the device's generator: for a runner that then advances the
        device's copy of the state itself (batch/), not this object."""
        if not self.noisy:
            return np.zeros((1, 6))
        parts = [self._noise[self._j:]]
        have = len(parts[0])
        while have < n:
            parts.append(self.rng.standard_normal((NOISE_BLOCK, 6)))
            have += NOISE_BLOCK
        return np.concatenate(parts)[:n]

    def observe(self) -> np.ndarray:
        return self.obs

    def warm_up(self) -> None:
        """Load (or compile) the physics kernels now, on copies (simulation only)."""
        if self.coef is not None:
            plant.plant_advance(self.coef, self.dp, self.lp, self.st.copy(), self.tm.copy(), self.cmd.copy(),
                                self.rest, self.exo, 0, self._noise[0], self.obs.copy(), self.tr.copy())
        else:
            plant.plant_substep(self.dp, self.lp, self.st.copy(), self.tm.copy(), self.cmd.copy(),
                                0.0, 0.0, 0.0, 0.0, float(self.dp[plant.DP.dt]))

    def truth(self) -> np.ndarray:
        return self.tr

    def enable(self) -> None:
        """Power the actuators (a real driver: enable the amplifiers, release the brakes)."""
        self.enabled = True

    def disable(self) -> None:
        """Zero the command and stay off: later commands are ignored (counted in `refused`)."""
        self.cmd[:] = 0.0
        self.enabled = False

    def _command(self, u: np.ndarray) -> None:
        if self.enabled:
            self.cmd[:] = u
        else:
            self.refused += 1

    def advance(self) -> None:
        rnd = self._draw()
        k = 0
        if self.intent is not None:
            k = self.intent.at(self.k)
            self.rest, self.exo = self.intent.rest, self.intent.exo
        if self.coef is not None:
            plant.plant_advance(self.coef, self.dp, self.lp, self.st, self.tm, self.cmd, self.rest, self.exo,
                                k, rnd, self.obs, self.tr)
        else:                                     # Pinocchio's terms between the substeps
            n = int(self.dp[plant.DP.substeps])
            for _ in range(n):
                plant.plant_substep(self.dp, self.lp, self.st, self.tm, self.cmd, self.rest[k, 0], self.rest[k, 1],
                                    self.exo[k, 0], self.exo[k, 1], self.dp[plant.DP.dt] / n)
                self._terms()
            plant.sense(self.dp, self.st, self.tm, rnd, self.obs, self.tr)
        self.k += 1


class SimMasterDevice(_SimArm):
    """A small 2-link haptic device held by a simulated operator (eq. 3, hand mass lumped)."""

    def __init__(self, cfg: Master, timing: Timing, rng: np.random.Generator, base_dir: Path | None = None):
        op = cfg.operator
        super().__init__(cfg.device, cfg.noise, timing, rng, Hand(op.M_h, op.B_h, op.K_h).params(), +1.0, True)
        self.intent = IntentBlocks(op.rest, op.force, timing.Ts, timing.n_ticks, base_dir)
        self.rest, self.exo = self.intent.rest, self.intent.exo
        self.limit = cfg.force_limit

    def command_force(self, f: np.ndarray) -> None:
        self._command(f)


def make_environment(env: Environment):
    if env.kind == "attached":
        return AttachedEnvironment(env.M_e, env.B_e, env.K_e, np.array(env.x_e0))
    return Wall(env.M_e, env.B_e, env.K_e, np.array(env.wall_normal), np.array(env.wall_position))


class SimSlaveRobot(_SimArm):
    """The RR slave arm touching the simulated environment (eq. 2, environment mass lumped)."""

    def __init__(self, cfg: Slave, env: Environment, timing: Timing, rng: np.random.Generator):
        self.env = make_environment(env)
        # F_e: the force the slave exerts on the environment
        super().__init__(cfg.arm, cfg.noise, timing, rng, self.env.params(), -1.0, False)

    def command_torque(self, tau: np.ndarray) -> None:
        self._command(tau)
