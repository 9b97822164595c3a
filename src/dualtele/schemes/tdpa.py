"""The TDPA scheme: the direct scheme with a time-domain passivity observer and controller at
both ends of every channel (control/tdpa.py, nodes/tdpa.py). Its parameters: `schemes.tdpa`
and `schemes.slave_pd`."""

from __future__ import annotations

from dualtele.config.base import Q, Strict
from dualtele.nodes.tdpa import MASTER, SLAVE
from dualtele.schemes import _baseline
from dualtele.schemes._baseline import M_ENDS, S_ENDS, per_channel
from dualtele.schemes.registry import Scheme
from dualtele.topology import Signal


class TdpaCfg(Strict):
    control: bool = Q(True, "-", "run the passivity controllers (false: observers only, the direct scheme "
                      "with its channels' energies recorded)")


def _energies(ends: tuple) -> tuple:
    return (*per_channel("E_in", 1, "J", "energy in at this end of the channel to {end} (TDPA, sent)", ends, True),
            *per_channel("E_out", 1, "J", "energy out at this end of the channel to {end} (TDPA)", ends),
            *per_channel("E_pc", 1, "J", "energy the passivity controller dissipated on the channel to {end}", ends))


SCHEME = Scheme(
    name="tdpa", wire=3, colour="tab:purple",
    doc="direct force reflection with time-domain passivity control on every channel",
    signals=_baseline.signals(
        (*_energies(M_ENDS), Signal("F_pc", 2, "N", "force the passivity controllers added (opposing the hand)")),
        (*_energies(S_ENDS), Signal("v_pc", 2, "m/s", "velocity the passivity controllers took off the reference"))),
    master=MASTER, slave=SLAVE,
    panel=_baseline.PANEL, config={**_baseline.CONFIG, "tdpa": TdpaCfg},
)
