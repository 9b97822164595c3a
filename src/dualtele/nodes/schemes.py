"""The node objects of an experiment's control scheme (`scheme:`, docs/schemes.md): the one
`MasterNode` and `SlaveNode` with the laws its declaration names (dualtele/schemes/). Every node
object has the same interface (nodes/node.py), so one NodeLoop and every runner drive any scheme."""

from __future__ import annotations

from dualtele.schemes import registry
from dualtele.nodes.node import MasterNode, SlaveNode


def make_master(cfg, name: str, device) -> MasterNode:
    return MasterNode(cfg, name, device, registry.get(cfg.scheme).master)


def make_slave(cfg, robot) -> SlaveNode:
    return SlaveNode(cfg, robot, registry.get(cfg.scheme).slave)
