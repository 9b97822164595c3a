"""What a scheme's module imports (docs/extending.md): the declaration, the blocks and index
tables a law is written over, the shared signals, and the compiled pieces every shipped law
is built from. A scheme written against these names alone keeps working as the framework
changes around them.

    from dualtele.plugin import Scheme, Law, Field, kernel, ...
    SCHEME = Scheme(name="pp", signals=baseline_signals(), master=Law(...), slave=Law(...), ...)
"""

from __future__ import annotations

from dualtele.blocks import Entry, Field, own
from dualtele.config.base import Q, Strict
from dualtele.control.baseline import pd_axis
from dualtele.devices.interfaces import OBS
from dualtele.jit import kernel
from dualtele.nodes.baseline import (PD_SLAVE_INDEX, PD_SLAVE_PARAMS, PDP, master_end, pack_pd, reference,
                                     slave_end)
from dualtele.nodes.common import (MASTER_INDEX, MASTER_PARAMS, MASTER_STATE, MI, MP, SLAVE_INDEX, SLAVE_PARAMS,
                                   SLAVE_STATE, Law, desired_hand_force, node_begin, slave_begin)
from dualtele.schemes._baseline import CONFIG as BASELINE_CONFIG
from dualtele.schemes._baseline import PANEL as TRACKING_PANEL
from dualtele.schemes._baseline import per_channel
from dualtele.schemes._baseline import signals as baseline_signals
from dualtele.schemes.registry import LinearModel, Panel, Scheme
from dualtele.topology import Signal

__all__ = [
    "Scheme", "Panel", "LinearModel", "Law", "Field", "Entry", "own", "Q", "Strict", "Signal", "kernel", "OBS",
    "MASTER_PARAMS", "MASTER_STATE", "MASTER_INDEX", "MP", "MI", "SLAVE_PARAMS", "SLAVE_STATE", "SLAVE_INDEX",
    "PD_SLAVE_PARAMS", "PD_SLAVE_INDEX", "PDP", "node_begin", "slave_begin", "desired_hand_force", "master_end",
    "slave_end", "reference", "pd_axis", "pack_pd", "baseline_signals", "per_channel", "BASELINE_CONFIG",
    "TRACKING_PANEL",
]
