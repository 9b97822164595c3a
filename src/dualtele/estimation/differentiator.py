"""Measured acceleration: finite difference of the measured velocity, first-order low-pass.

This is what each master sends as its acceleration for the slave's feedforward (see the
sampled-data caution in docs/control.md). Pure step over (previous velocity, filtered value).
"""

from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np


class DiffState(NamedTuple):
    v_prev: np.ndarray
    a: np.ndarray
    started: bool = False


def lowpass_coefficient(cutoff_hz: float, Ts: float) -> float:
    """Exact discretisation of a first-order lag: a += beta (u - a)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * Ts)


def diff_step(s: DiffState, v: np.ndarray, Ts: float, beta: float) -> DiffState:
    if not s.started:                  # no previous sample: no acceleration yet
        return DiffState(v, s.a, True)
    raw = (v - s.v_prev) / Ts
    return DiffState(v, s.a + beta * (raw - s.a), True)
