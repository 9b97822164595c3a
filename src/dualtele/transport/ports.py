"""Free loopback TCP ports for the derived Zenoh endpoints (tests, benchmarks, scripts)."""

from __future__ import annotations

import random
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
