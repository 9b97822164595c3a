"""Magnitude check of decoded messages: the `validate=` hook of `transport.inbox.Inbox`.

The codec already rejects what is malformed (size, magic, version, kind, sender, NaN/inf).
This check rejects what is well formed but absurd: a field whose magnitude on any axis lies
beyond the limits of the `safety` block. Each rejection has its own reason code, so the
inbox's per-reason drop counters say which limit was hit.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from dualtele.config import Safety
from dualtele.messages.types import MasterState, Message

# field -> which limit applies
MASTER_LIMITS = {"x": "position", "xd": "velocity", "acc": "acceleration", "a_model": "acceleration",
                 "f_h": "force"}
SLAVE_LIMITS = {"x": "position", "xd": "velocity", "f_e": "force"}
REASONS = tuple(f"absurd_{k}" for k in ("position", "velocity", "acceleration", "force"))


def make_validator(s: Safety) -> Callable[[Message], str | None]:
    limit = {"position": s.max_position, "velocity": s.max_velocity,
             "acceleration": s.max_acceleration, "force": s.max_force}

    def validate(m: Message) -> str | None:
        table = MASTER_LIMITS if isinstance(m, MasterState) else SLAVE_LIMITS
        for fname, kind in table.items():
            v = getattr(m, fname)
            if not float(np.max(np.abs(v))) <= limit[kind]:     # also False for NaN
                return f"absurd_{kind}"
        return None
    return validate
