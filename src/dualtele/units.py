"""Time on the integer nanosecond grid that every clock of the package counts in."""

from __future__ import annotations

import numpy as np

NONE = int(np.iinfo(np.int64).min)     # "no such time yet": an int64 stamp [ns] not set


def seconds_to_ns(s: float) -> int:
    return int(round(s * 1e9))
