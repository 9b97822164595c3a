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
from dualtele.messages.types import MasterState, Message, SlaveState

# field -> which limit applies
MASTER_LIMITS = {"x": "position", "xd": "velocity", "acc": "acceleration", "a_model": "acceleration",
                 "f_h": "force"}
SLAVE_LIMITS = {"x": "position", "xd": "velocity", "f_e": "force"}
REASONS = tuple(f"absurd_{k}" for k in ("position", "velocity", "acceleration", "force"))


def make_validator(s: Safety) -> Callable[[Message], str | None]:
    limit = {"position": s.max_position, "velocity": s.max_velocity,
             "acceleration": s.max_acceleration, "force": s.max_force}
    # one limit per payload value (2 per field), so a message is checked in one comparison
    tables = {}
    for cls, table in ((MasterState, MASTER_LIMITS), (SlaveState, SLAVE_LIMITS)):
        kinds = [k for k in table.values() for _ in range(2)]
        tables[cls] = (tuple(table), np.array([limit[k] for k in kinds]), kinds)

    def validate(m: Message) -> str | None:
        fields, lim, kinds = tables[type(m)]
        vals = np.concatenate([getattr(m, f) for f in fields])
        ok = np.abs(vals) <= lim                       # False for NaN as well
        if ok.all():
            return None
        return f"absurd_{kinds[int(np.argmin(ok))]}"   # the first field out of its limit
    return validate
