"""Energies of a run, from its records: what the operators did on the masters, what the slave
did on the environment, and, under the wave and TDPA schemes, each channel's energy balance
and what the passivity controllers dissipated (docs/schemes.md).

A channel's balance is the energy its two ends have put into it, minus what they took out,
at each recorded tick (both ends' records share the tick grid): the waves in flight (wave
scheme, from the ends' E_<end>), or sum(E_in) - sum(E_out) (TDPA). Passivity of the channel
is this balance never going below zero.
"""

from __future__ import annotations

import numpy as np

from dualtele.topology import CHANNELS

# per channel: (node, the node's name for its end of that channel), both ends
ENDS = {"d1": (("m1", "s"), ("slave", "m1")), "d2": (("m2", "s"), ("slave", "m2")), "d3": (("m1", "o"), ("m2", "o"))}


def _common_len(data: dict) -> int:
    return min(len(data[n]["t"]) for n in data)


def channel_balance(data: dict, scheme: str) -> dict[str, np.ndarray]:
    """Per channel (d1, d2, d3) its energy balance [J] at every recorded tick ({} for a scheme
    without channel energies)."""
    n = _common_len(data)
    out = {}
    for ch in (c.name for c in CHANNELS):
        total = np.zeros(n)
        for node, end in ENDS[ch]:
            cols = data[node]
            if scheme == "wave":
                total += np.asarray(cols[f"E_{end}"][:n])
            elif scheme == "tdpa":
                total += np.asarray(cols[f"E_in_{end}"][:n]) - np.asarray(cols[f"E_out_{end}"][:n])
            else:
                return {}
        out[ch] = total
    return out


def dissipated(data: dict, scheme: str) -> dict[str, float]:
    """Per channel, the energy the passivity controllers at its two ends dissipated [J] (TDPA)."""
    if scheme != "tdpa":
        return {}
    return {ch: float(sum(data[node][f"E_pc_{end}"][-1] for node, end in ENDS[ch])) for ch in ENDS}


def work(data: dict) -> dict[str, float]:
    """Work [J] of each hand on its master (F_h . xd) and of the slave on the environment
    (F_e . xd), from the true recorded signals over the recorded ticks; positive: delivered."""
    def w(node: str, force: str) -> float:
        c = data[node]
        if len(c["t"]) < 2:
            return 0.0
        p = c[f"{force}_x"] * c["xd_x"] + c[f"{force}_y"] * c["xd_y"]
        return float(np.sum(p) * (c["t"][1] - c["t"][0]))
    return {"hand_m1": w("m1", "F_h"), "hand_m2": w("m2", "F_h"), "environment": w("slave", "F_e")}
