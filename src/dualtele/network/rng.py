"""Counter-based random numbers: a draw is a pure function of (key, sequence number, stream),
so the same message gets the same impairment in every runner, whatever came before it.

splitmix64 (Steele, Lea, Flood 2014) as the mixing function: one 64-bit multiply-xorshift
chain per draw, a few nanoseconds compiled, and it passes BigCrush as a counter-based
generator. `key` mixes `timing.seed` with the direction's index (model.direction_seed).
"""

from __future__ import annotations

import math

import numpy as np

from dualtele.blocks import codes
from dualtele.jit import kernel

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
S30, S27, S31, S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
INV53 = 1.0 / 9007199254740992.0          # 2^-53

# streams of one message (each draw its own)
ST = codes("random stream", ("jitter", "jitter2", "tail", "loss", "ge", "ge_loss", "dup", "dup_jitter", "dup_jitter2",
                               "dup_tail"))


@kernel
def mix64(z):
    """splitmix64's finaliser of a uint64."""
    z = (z ^ (z >> S30)) * M1
    z = (z ^ (z >> S27)) * M2
    return z ^ (z >> S31)


@kernel
def uniform(key, seq, stream):
    """A uniform draw in (0, 1) for (key, seq, stream); never exactly 0 or 1."""
    z = mix64(key ^ (np.uint64(seq) * GOLDEN) ^ (np.uint64(stream + 1) * M2))
    return (np.float64(z >> S11) + 0.5) * INV53


@kernel
def normal(key, seq, stream, stream2):
    """A standard normal draw (Box-Muller of two uniforms)."""
    u1 = uniform(key, seq, stream)
    u2 = uniform(key, seq, stream2)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


PARETO_CAP = 8.0    # the pareto-normal sample is clipped here (~0.1 % of draws reach it): no absurd delays


@kernel
def pareto_normal(key, seq, stream, stream2, stream_tail):
    """netem-like heavy-tailed jitter: (N + 3 P) / 4 with N standard normal and P a Pareto
    (shape 3) centred on 0 and scaled by 4/3, independent; clipped at +-PARETO_CAP."""
    n = normal(key, seq, stream, stream2)
    u = uniform(key, seq, stream_tail)
    p = (4.0 / 3.0) * ((1.0 - u) ** (-1.0 / 3.0) - 1.5)
    x = 0.25 * n + 0.75 * p
    return min(max(x, -PARETO_CAP), PARETO_CAP)
