"""Ports of the Zenoh endpoints: free blocks for tests and scripts, and the check that a run's
listen ports are free before its nodes start (one message naming the port, not a Zenoh error)."""

from __future__ import annotations

import errno
import random
import re
import socket
import uuid


def port_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_base_port(n: int = 3) -> int:
    """A base port with n consecutive free ports, chosen at random below the ephemeral range
    (32768-60999 on Linux), so that concurrent runs rarely collide."""
    rng = random.Random(uuid.uuid4().int)
    for _ in range(200):
        base = rng.randrange(20000, 32000)
        if all(port_free(base + i) for i in range(n)):
            return base
    raise RuntimeError("no free block of ports between 20000 and 32000")


def _bindable(proto: str, host: str, port: int) -> bool:
    """False only if the address is in use (a listener holds it): a port in TIME_WAIT, as
    Zenoh binds with SO_REUSEADDR, and an address that is not on this host, both count as free."""
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    try:
        infos = socket.getaddrinfo(host.strip("[]"), port, type=kind)
    except OSError:
        return True
    for fam, typ, pr, _, addr in infos[:1]:
        with socket.socket(fam, typ, pr) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError as e:
                return e.errno != errno.EADDRINUSE
    return True


def busy_endpoints(endpoints) -> list[tuple[str, int]]:
    """(endpoint, port) of the tcp/tls/udp/quic endpoints whose port is already in use here."""
    busy = []
    for e in endpoints:
        proto, _, rest = e.partition("/")
        if proto not in ("tcp", "tls", "udp", "quic"):
            continue
        host, _, port = rest.split("?", 1)[0].split("#", 1)[0].rpartition(":")
        try:
            port_n = int(port)
        except ValueError:
            continue
        if port_n and not _bindable("udp" if proto in ("udp", "quic") else "tcp", host, port_n):
            busy.append((e, port_n))
    return busy


def port_advice(tr, node: str, endpoint: str, port: int) -> str:
    """The one message for a listen port already in use, and what to do."""
    derived = getattr(tr.listen, node) is None
    how = (f"choose free ports with --set transport.base_port=N (the three nodes use N, N+1, N+2; now "
           f"{tr.base_port})" if derived else f"choose another port in transport.listen.{node}")
    return (f"transport: {node} cannot listen on {endpoint}: port {port} is already in use (another run on "
            f"this machine?); {how}")


def session_problem(tr, node: str, err: str, listen) -> str:
    """One message for a Zenoh session that does not open: a port in use (taken after the
    check), or Zenoh's own words without its Rust source paths."""
    if "Address already in use" in err:
        m = re.search(r"bound to (\w+/\S+?:(\d+))", err)
        ep, port = (m.group(1), int(m.group(2))) if m else (", ".join(listen), 0)
        return port_advice(tr, node, ep, port)
    err = re.sub(r" at /\S+\.rs:\d+", "", err)
    return f"transport: cannot open the Zenoh session for {node} (listen {list(listen)}): {err}"
