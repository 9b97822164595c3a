"""Which node objects run an experiment's control scheme (`scheme:`, docs/schemes.md): the
paper's MasterNode and SlaveNode, or the baseline nodes with the scheme's laws. Every node
object has the same interface (name, layout, guard, warm_up, tick), so one NodeLoop and both
runners drive any scheme."""

from __future__ import annotations

import importlib

from dualtele.topology import SCHEMES

_LAW_MODULES = {"direct": "dualtele.nodes.direct", "wave": "dualtele.nodes.wave", "tdpa": "dualtele.nodes.tdpa"}


def laws(scheme: str):
    """(master Law, slave Law) of a baseline scheme."""
    if scheme not in _LAW_MODULES:
        raise ValueError(f"unknown baseline scheme {scheme!r} (one of {', '.join(SCHEMES[1:])})")
    m = importlib.import_module(_LAW_MODULES[scheme])
    return m.MASTER, m.SLAVE


def make_master(cfg, name: str, device):
    if cfg.scheme == "paper":
        from dualtele.nodes.master import MasterNode
        return MasterNode(cfg, name, device)
    from dualtele.nodes.baseline import BaselineMaster
    return BaselineMaster(cfg, name, device, laws(cfg.scheme)[0])


def make_slave(cfg, robot):
    if cfg.scheme == "paper":
        from dualtele.nodes.slave import SlaveNode
        return SlaveNode(cfg, robot)
    from dualtele.nodes.baseline import BaselineSlave
    return BaselineSlave(cfg, robot, laws(cfg.scheme)[1])
