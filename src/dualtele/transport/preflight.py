"""Checks a node (or `launch`) makes before it writes anything: its credentials and its
listen ports. Each problem is one `ConfigError` (exit 2, one message, no traceback), raised
before `config.yaml`, a CSV or a log is written into the run folder (docs/faults.md)."""

from __future__ import annotations

from dualtele.config import ConfigError, Experiment
from dualtele.topology import NODES
from dualtele.transport.credentials import Credentials, check_credentials, node_credentials
from dualtele.transport.ports import busy_endpoints, port_advice
from dualtele.transport.zenoh_config import listen_endpoints


def check_ports(cfg: Experiment, nodes=NODES) -> None:
    """The listen ports of `nodes` on this host are free (a second run on the same ports would
    otherwise fail inside Zenoh, once per node)."""
    tr = cfg.transport
    for n in nodes:
        busy = busy_endpoints(listen_endpoints(tr, n))
        if busy:
            raise ConfigError(port_advice(tr, n, *busy[0]))


def node_preflight(cfg: Experiment, node: str, log=None) -> Credentials:
    """`dualtele node`: this node's credentials (read once: `launch`'s pipe cannot be read
    twice) and its listen ports."""
    creds = node_credentials(cfg, node, log)
    check_ports(cfg, (node,))
    return creds


def launch_preflight(cfg: Experiment) -> None:
    """`dualtele launch`: the credentials the config names (none named: the launcher makes
    them per run); `check_ports` follows once the output folder is known to be fine."""
    check_credentials(cfg, all_nodes=True)
