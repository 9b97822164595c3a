"""The node objects: one `MasterNode` and one `SlaveNode` for every scheme, each the compiled
tick of a `Law` (its scheme's, dualtele/schemes/) wired to a device; the runtime owns the
clock, the bus and the records, and the same object runs in the lock-step runner and in a
process.

A node's vectors are its law's declared blocks (nodes/common.py): `P` (parameters, packed
from the config by name), `S` (state), `T` (the arm terms), `ix` (the index table into its
signal vector, topology.py). Every node has: `name`, `law` (its scheme's Law for its role),
`P`, `S`, `T`, `coef`, `ix`, `closed`, `guard`, `cmd` (the command's columns
in the vector: F_cmd or tau), `warm_up(row)`, `tick(t_ns, row, g, entered_safe)`, and
`params` (P by name), `pre_tick(obs)`: what runs in Python before the kernel (Pinocchio's terms where there is no
closed form, the filterpy recursion of a "recursive" observer), `python_steps` naming it.
"""

from __future__ import annotations

import numpy as np

from dualtele.control.master import reflected_weights
from dualtele.devices.interfaces import N_TRUTH, OBS
from dualtele.devices.rr import N_TERMS, pinocchio_terms
from dualtele.devices.sim import arm_terms
from dualtele.estimation.kalman import initial_state, make_observer, recursive_step
from dualtele.nodes.common import NS, Law
from dualtele.safety import SafetyGuard
from dualtele.topology import layout


def observer_fields(model, recursive: bool) -> dict:
    """The observer's fields of a node's parameters (nodes/common.py NODE_PARAMS)."""
    K = np.zeros(8) if model.K is None else np.ascontiguousarray(model.K).reshape(8)
    return dict(obs_A=model.A.reshape(16), obs_K=K, obs_b1=model.B[1], obs_ext=recursive)


def stop_fade(guard, row: np.ndarray, cmd) -> np.ndarray:
    """The command at `cmd` in the vector, scaled in place by a stop ramp's factor (1 until a
    stop, then down to 0: safety/guard.py), so the device gets and the record keeps the same."""
    if guard.fade < 1.0:
        row[cmd] *= guard.fade
    return row[cmd]


class _Node:
    """What both roles' nodes do around their law's kernel."""

    def _build(self, cfg, name: str, device, law: Law, arm_cfg, peers: tuple[str, str]) -> None:
        self.name, self.law, self.device = name, law, device
        self.kernel = law.tick
        self.layout = layout(name, cfg.scheme)
        self.Ts = cfg.timing.Ts
        self.arm, coef = arm_terms(arm_cfg)
        self.closed = coef is not None            # closed-form terms, else Pinocchio's
        self.coef = coef if coef is not None else np.zeros(1)
        self.m_nom = float(np.mean(np.diag(self.arm.task_inertia(self.arm.q_home))))   # apparent mass at home
        self.S = law.state.zeros()
        self.T = np.zeros(N_TERMS)
        self.ix = law.index.build(self.layout, name)
        self.guard = SafetyGuard(cfg.safety, name, peers, self.Ts)
        self._no_truth = np.zeros(N_TRUTH)

    def _observer(self, mkb: tuple[float, float, float], sign: float, obs_cfg) -> dict:
        m, b, k = mkb
        self.obs_model = make_observer(m, b, k, sign, self.Ts, obs_cfg)
        self._cov = initial_state(self.obs_model).P          # the recursive filter's covariances, else None
        return observer_fields(self.obs_model, self._cov is not None)

    @property
    def params(self):
        """The parameters by name (the law's declared block read from P)."""
        return self.law.params.record(self.P)

    @property
    def recursive(self) -> bool:
        """The observer is the recursive filter (filterpy, before the kernel)."""
        return self._cov is not None

    @property
    def python_steps(self) -> tuple[str, ...]:
        """What `pre_tick` does in Python each tick (empty: the kernel does everything)."""
        return (("Pinocchio terms",) if not self.closed else ()) + (("recursive observer",) if self.recursive else ())

    def pre_tick(self, obs: np.ndarray) -> None:
        """Before the kernel, for the observation `obs`: Pinocchio's terms into T where there is
        no closed form, and the recursive observer's step on the state X (input: last tick's)."""
        if not self.closed:
            pinocchio_terms(self.arm, obs[OBS.q:OBS.q + 2], obs[OBS.qd:OBS.qd + 2], self.T)
        if self._cov is not None:
            X = self.S[NS.X:NS.X + 8].reshape(4, 2)
            X[:], self._cov = recursive_step(self.obs_model, X, self._cov, self.S[NS.u_prev:NS.u_prev + 2],
                                             obs[OBS.x:OBS.x + 2], obs[OBS.xd:OBS.xd + 2])

    def sense(self) -> tuple[np.ndarray, np.ndarray]:
        """The device's observation and truth (zeros where it has none), after `pre_tick`."""
        obs, tr = self.device.observe(), self.device.truth()
        if getattr(self.device, "fault", None) is not None:     # a haptic device's safety layer tripped
            self.guard.begin_stop(f"device fault: {self.device.fault}", 1)      # (devices/hardware.py)
        self.pre_tick(obs)
        return obs, (tr if tr is not None else self._no_truth)

    def _warm(self, row: np.ndarray, *extra) -> None:
        """Call the kernel once on copies of the state and vector, so that it is loaded (or
        compiled) before the clock starts and the first tick runs at speed."""
        obs, tr = self.device.observe(), self.device.truth()
        T = self.T.copy()
        if not self.closed:
            pinocchio_terms(self.arm, obs[OBS.q:OBS.q + 2], obs[OBS.qd:OBS.qd + 2], T)
        self.kernel(self.P, self.S.copy(), self.coef, T, self.ix, obs.copy(),
                    (tr if tr is not None else np.zeros(N_TRUTH)).copy(), row.copy(), 0.0, 1.0, False, *extra)


class MasterNode(_Node):
    """A master (m1 or m2) under any scheme's master law."""

    def __init__(self, cfg, name: str, device, law: Law):
        if name not in ("m1", "m2") or law.role != "master":
            raise ValueError(f"a master node is m1 or m2 with a master law, not {name!r} with {law.name!r}")
        mc = getattr(cfg, name)
        self.other = "m2" if name == "m1" else "m1"
        self._build(cfg, name, device, law, mc.device, ("slave", self.other))
        obs = self._observer(law.observer(cfg, name) if law.observer else (self.m_nom, 0.0, 0.0), +1.0, mc.observer)
        a = cfg.alpha
        w_fe, w_fo = reflected_weights(a, name)
        w_xs, w_xo = (a, 1.0 - a) if name == "m1" else (1.0 - a, a)
        self.P = law.params.pack(
            Ts=self.Ts, closed=self.closed, truth=device.truth() is not None, sensor=mc.force_source == "sensor",
            w_fe=w_fe, w_fo=w_fo, w_xs=w_xs, w_xo=w_xo, F_lim=mc.force_limit, damping=cfg.safety.master_damping,
            **obs, **law.pack(cfg, name))
        self.cmd = self.layout["F_cmd"]

    def warm_up(self, row: np.ndarray) -> None:
        self._warm(row)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        """One tick: `row` is the node's signal vector (received blocks already current), g the
        law's weight; `entered_safe` is the slave's cue to hold (a master holds nothing)."""
        obs, tr = self.sense()
        self.kernel(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe)
        self.device.command_force(stop_fade(self.guard, row, self.cmd))


class SlaveNode(_Node):
    """The slave under any scheme's slave law."""

    def __init__(self, cfg, robot, law: Law):
        if law.role != "slave":
            raise ValueError(f"a slave node takes a slave law, not {law.name!r}")
        sc = cfg.slave
        self._build(cfg, "slave", robot, law, sc.arm, ("m1", "m2"))
        obs = self._observer((self.m_nom, 0.0, 0.0), -1.0, sc.observer)
        self.P = law.params.pack(
            Ts=self.Ts, closed=self.closed, truth=robot.truth() is not None, sensor=sc.force_source == "sensor",
            alpha=cfg.alpha, tau_lim=sc.torque_limit, m_nom=self.m_nom, K_hold=cfg.safety.hold_stiffness,
            B_hold=cfg.safety.hold_damping, **obs, **law.pack(cfg, "slave"))
        self.cmd = self.layout["tau"]
        self._started = False

    def warm_up(self, row: np.ndarray) -> None:
        self._warm(row, True)

    def tick(self, t_ns: int, row: np.ndarray, g: float, entered_safe: bool = False) -> None:
        obs, tr = self.sense()
        hold_now = entered_safe or not self._started     # went safe now (or the first tick): hold here
        self._started = True
        self.kernel(self.P, self.S, self.coef, self.T, self.ix, obs, tr, row, t_ns * 1e-9, g, self.guard.safe,
                    hold_now)
        self.device.command_torque(stop_fade(self.guard, row, self.cmd))
