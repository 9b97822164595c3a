"""The wave scheme: wave variables on every channel (control/wave.py, nodes/wave.py): each
master renders its lines' forces, the slave's PD follows the alpha-weighted junction of d1 and
d2. Its parameters: `schemes.wave` and `schemes.slave_pd`."""

from __future__ import annotations

from dualtele.config.base import Q, Strict
from dualtele.nodes.wave import MASTER, SLAVE
from dualtele.schemes import _baseline
from dualtele.schemes._baseline import M_ENDS, S_ENDS, per_channel
from dualtele.schemes.registry import Scheme


class WaveCfg(Strict):
    b: float = Q(20.0, "N s/m", "wave impedance of the master-slave channels (d1, d2)", gt=0)
    b_masters: float = Q(20.0, "N s/m", "wave impedance of the master-master channel d3 (0: no d3 line)", ge=0)


_W = "sqrt(W)"
SCHEME = Scheme(
    name="wave", wire=2, colour="tab:green",
    doc="wave variables on every channel",
    signals=_baseline.signals(
        (*per_channel("wave", 2, _W, "wave variable sent to {end}", M_ENDS, True),
         *per_channel("F_w", 2, "N", "force of the wave channel to {end} (opposing the hand)", M_ENDS),
         *per_channel("E", 1, "J", "energy in at this end of the wave channel to {end}", M_ENDS)),
        (*per_channel("wave", 2, _W, "wave variable sent to {end}", S_ENDS, True),
         *per_channel("E", 1, "J", "energy in at this end of the wave channel to {end}", S_ENDS))),
    master=MASTER, slave=SLAVE,
    panel=_baseline.PANEL, config={**_baseline.CONFIG, "wave": WaveCfg},
)
