"""Typed messages exchanged by the nodes: sender, sequence number, send time, payload.

Master i sends its state to the slave and to the other master; the slave sends its state to
both masters (the relay scheme: every term the controllers need arrives this way, none is
delayed on purpose).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

NODES = ("m1", "m2", "slave")


class MasterState(NamedTuple):
    sender: str            # "m1" | "m2"
    seq: int               # 1, 2, ... per sender
    t_send_ns: int         # sender's experiment clock at publication [ns]
    x: np.ndarray          # (2,) m, measured position from home
    xd: np.ndarray         # (2,) m/s
    acc: np.ndarray        # (2,) m/s^2, measured (filtered finite difference)
    a_model: np.ndarray    # (2,) m/s^2, the model acceleration a_mi of eqs. 12-13
    f_h: np.ndarray        # (2,) N, the hand force the master's controller used (estimate or sensor)

    FIELDS = ("x", "xd", "acc", "a_model", "f_h")


class SlaveState(NamedTuple):
    sender: str            # "slave"
    seq: int
    t_send_ns: int
    x: np.ndarray          # (2,) m
    xd: np.ndarray         # (2,) m/s
    f_e: np.ndarray        # (2,) N, the environment force the slave's controller used

    FIELDS = ("x", "xd", "f_e")


Message = MasterState | SlaveState
