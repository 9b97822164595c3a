"""The control scheme of an experiment and the parameters of the baseline schemes
(docs/schemes.md): `scheme` selects one, the `schemes` block holds every baseline's
parameters (only the selected scheme's are used; the paper's own law keeps its parameters in
the `m1`, `m2` and `slave` blocks)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from dualtele.config.base import Q, Strict
from dualtele.topology import SCHEMES

SchemeName = Literal[SCHEMES]          # the schemes the signal declaration knows (topology.py)
SCHEME_DOC = ("control scheme: paper (the sliding-mode impedance law, eqs. 10-22), direct (force reflection "
              "without compensation), wave (wave variables on every channel), tdpa (direct with time-domain "
              "passivity control on every channel); docs/schemes.md")


class SlavePD(Strict):
    """The baselines' slave law: F_s = K (x_ref - x_s) + B (v_ref - xd_s), tau = J^T F_s + h."""
    K: float = Q(1000.0, "N/m", "stiffness of the slave's Cartesian PD", gt=0)
    B: float = Q(60.0, "N s/m", "damping of the slave's Cartesian PD", ge=0)


class WaveCfg(Strict):
    b: float = Q(20.0, "N s/m", "wave impedance of the master-slave channels (d1, d2)", gt=0)
    b_masters: float = Q(20.0, "N s/m", "wave impedance of the master-master channel d3 (0: no d3 line)", ge=0)


class TdpaCfg(Strict):
    control: bool = Q(True, "-", "run the passivity controllers (false: observers only, the direct scheme "
                      "with its channels' energies recorded)")


class Schemes(Strict):
    """Parameters of the baseline schemes (`scheme: direct | wave | tdpa`)."""
    slave_pd: SlavePD = Field(default_factory=SlavePD)
    wave: WaveCfg = Field(default_factory=WaveCfg)
    tdpa: TdpaCfg = Field(default_factory=TdpaCfg)


def scheme_field():
    return Q("paper", "-", SCHEME_DOC)
