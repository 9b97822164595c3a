"""Kalman-filter force observer (eqs. 36-49), per axis, state [x, xd, dF/dt, F].

The observed device is modelled per axis as  m xdd + b xd + k x = u + sign * F,
where u is a known input force and F the unknown one:
- master i (eqs. 36-42): m, b, k = M_id, B_id, K_id (the rendered impedance), u = -r_i,
  sign = +1, F = F_hi (the operator's hand force);
- slave (our extension): m = its nominal tip mass, b = k = 0, u = m a_s + F_e_used (what the
  computed torque commands), sign = -1, F = F_e.
The force is a random walk in its slope (eqs. 40-42). Both axes share the model, so the state
is a (4, 2) array whose columns are the axes. `observer_step` is pure: state in, state out.
With gain "steady" the gain is the converged (DARE) one, computed once at start-up; with
"recursive" the covariance is propagated each tick by filterpy's predict/update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy.linalg import solve_discrete_are

from dualtele.config import ObserverCfg

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class ObserverModel:
    A: np.ndarray          # (4, 4) eq. 43: augmented discrete dynamics
    B: np.ndarray          # (4,)   input column for u
    Q: np.ndarray          # (4, 4) process noise
    R: np.ndarray          # (2, 2) measurement noise
    K: np.ndarray | None   # (4, 2) steady-state gain, or None for the recursive filter
    P0: np.ndarray         # (4, 4) initial covariance (recursive filter)


class ObserverState(NamedTuple):
    X: np.ndarray                 # (4, 2): columns are the x and y axes
    P: tuple | None = None        # per-axis covariances (recursive filter only)

    @property
    def force(self) -> np.ndarray:
        return self.X[3]


def make_observer(m: float, b: float, k: float, sign: float, Ts: float, cfg: ObserverCfg) -> ObserverModel:
    """Build eqs. 43-44 for one device (shared by both axes)."""
    A = np.array([
        [1.0, Ts, 0.0, 0.0],
        [-k / m * Ts, 1.0 - b / m * Ts, 0.0, sign * Ts / m],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, Ts, 1.0],
    ])
    B = np.array([0.0, Ts / m, 0.0, 0.0])
    Q = np.diag([cfg.q_x, cfg.q_v, cfg.q_dF, cfg.q_F]) * Ts    # continuous intensities -> per tick
    R = np.diag([cfg.r_x, cfg.r_v])
    P0 = np.diag([cfg.r_x, cfg.r_v, 1e4, 1e2])
    K = steady_gain(A, Q, R) if cfg.gain == "steady" else None
    return ObserverModel(A, B, Q, R, K, P0)


def steady_gain(A: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The gain the filter converges to: P from the filter DARE, K = P H^T (H P H^T + R)^-1."""
    P = solve_discrete_are(A.T, H.T, Q, R)
    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)


def initial_state(model: ObserverModel) -> ObserverState:
    P = None if model.K is not None else (model.P0.copy(), model.P0.copy())
    return ObserverState(np.zeros((4, 2)), P)


def observer_step(model: ObserverModel, s: ObserverState, u_prev: np.ndarray,
                  z_x: np.ndarray, z_v: np.ndarray) -> ObserverState:
    """One tick: predict with the input applied over the last interval, update with [x, xd]."""
    if model.K is not None:
        X = model.A @ s.X
        X[1] += model.B[1] * u_prev                  # B has a single non-zero row (eq. 43)
        K = model.K
        X += K[:, 0:1] * (z_x - X[0]) + K[:, 1:2] * (z_v - X[1])
        return ObserverState(X, None)
    cols, Ps = [], []
    for ax in range(2):
        x, P = kf_predict(s.X[:, ax:ax + 1], s.P[ax], model.A, model.Q,
                          u=np.array([[u_prev[ax]]]), B=model.B.reshape(4, 1))
        x, P = kf_update(x, P, np.array([[z_x[ax]], [z_v[ax]]]), model.R, H)
        cols.append(x[:, 0])
        Ps.append(P)
    return ObserverState(np.stack(cols, axis=1), tuple(Ps))
