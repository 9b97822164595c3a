"""The one wire format (version 2), used by the in-memory bus and the Zenoh transport alike.

Layout, little endian: header `<4sBBBBQq` = magic b"DTEL", version, kind, sender id, reserved
(0), sequence number (u64), send time in ns (i64); then the payload: the sender's sent
signals (topology.py), float64, in the order of its signal vector — a byte copy of that
slice of the vector. Kinds and sizes follow from the declaration: kind 1 a master's state,
kind 2 the slave's, under the paper's scheme; every other scheme's messages have kinds of their
own, 1 + 2 w (masters) and 2 + 2 w (slave) for the stable wire id w its declaration gives
(dualtele/schemes/: the shipped ones 0-3, another's derived from its name, with a collision
check when it is loaded), so that a node never reads another scheme's payload as its own
(reason "kind", naming both schemes when the other is known here). `decode` checks size, magic, version, the reserved byte, kind,
sender and the values (finite, and within the receiver's limits when it passes them) and
raises `DecodeError` with a reason code (used for per-reason drop counters).
"""

from __future__ import annotations

import struct
import sys
from typing import NamedTuple

import numpy as np

from dualtele.messages.validate import first_beyond
from dualtele.schemes import registry
from dualtele.topology import NODES, ROLE, layout, payload_size

MAGIC = b"DTEL"
VERSION = 2
HEADER = struct.Struct("<4sBBBBQq")
ROLE_KINDS = {"master": 1, "slave": 2}
SENDER_IDS = {n: i + 1 for i, n in enumerate(NODES)}
SENDER_NAMES = {v: k for k, v in SENDER_IDS.items()}


def kind_of(node: str, scheme: str = "paper") -> int:
    """The header's kind byte of `node`'s messages under `scheme` (paper: 1 master, 2 slave)."""
    return ROLE_KINDS[ROLE[node]] + 2 * registry.get(scheme).wire_id


def message_size(node: str, scheme: str = "paper") -> int:
    """Bytes of one message of `node` under `scheme`."""
    return HEADER.size + 8 * payload_size(node, scheme)


def scheme_of_kind(kind: int) -> str | None:
    """The name of the loaded scheme whose messages have this kind, or None."""
    for s in registry.loaded():
        if (kind - 1) // 2 == s.wire_id:
            return s.name
    return None


_ROLE_KIND = {SENDER_IDS[n]: ROLE_KINDS[ROLE[n]] for n in NODES}
_LE = sys.byteorder == "little"


class DecodeError(ValueError):
    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class Decoded(NamedTuple):
    sender: str
    seq: int
    t_send_ns: int
    values: np.ndarray       # read-only view of the payload, the sender's sent signals
    scheme: str = "paper"

    def field(self, name: str) -> np.ndarray:
        """One sent signal by name (e.g. "x_meas")."""
        return self.values[_payload_slices(self.sender, self.scheme)[name]]


def _payload_slices(node: str, scheme: str) -> dict:
    lay = layout(node, scheme)
    s0 = lay.sent.start
    out = {}
    for name, where in lay.index.items():
        if isinstance(where, slice) and lay.sent.start <= where.start < lay.sent.stop:
            out[name] = slice(where.start - s0, where.stop - s0)
        elif isinstance(where, int) and lay.sent.start <= where < lay.sent.stop:
            out[name] = slice(where - s0, where - s0 + 1)
    return out


class Encoder:
    """A node's messages: `enc(seq, t_ns, payload)` -> bytes, payload the sent slice of its vector."""

    def __init__(self, node: str, scheme: str = "paper"):
        self.node = node
        self.kind = kind_of(node, scheme)
        self.sid = SENDER_IDS[node]
        self.n = payload_size(node, scheme)

    def __call__(self, seq: int, t_ns: int, payload: np.ndarray) -> bytes:
        body = payload.tobytes() if _LE else payload.astype("<f8").tobytes()
        return HEADER.pack(MAGIC, VERSION, self.kind, self.sid, 0, seq, t_ns) + body


def encode(sender: str, seq: int, t_ns: int, values, scheme: str = "paper") -> bytes:
    """One message of `sender` with the given payload values (tests, tools)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    n = payload_size(sender, scheme)
    if v.shape != (n,):
        raise ValueError(f"{sender} sends {n} values, got shape {v.shape}")
    return Encoder(sender, scheme)(seq, t_ns, v)


def decode(buf: bytes | bytearray | memoryview, limits: dict | None = None, expect: str | None = None,
           scheme: str = "paper") -> Decoded:
    """Check and decode one message. `limits`: per sender, the magnitude limit of each payload
    value (messages/validate.py, for the same scheme); without it only finiteness is checked.
    `expect`: the only sender accepted (reason "sender" otherwise). `scheme`: the receiver's
    (a message of another scheme: reason "kind")."""
    if not isinstance(buf, bytes):
        buf = bytes(buf)
    if len(buf) < HEADER.size:
        raise DecodeError("size", f"{len(buf)} bytes, header needs {HEADER.size}")
    magic, ver, kind, sid, reserved, seq, t_ns = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise DecodeError("magic", repr(magic))
    if ver != VERSION:
        raise DecodeError("version", f"got {ver}, speak {VERSION}")
    if reserved != 0:                        # version 2 writes 0: anything else is not ours
        raise DecodeError("reserved", str(reserved))
    if kind == 0:
        raise DecodeError("kind", str(kind))
    if sid not in SENDER_NAMES or (kind - 1) % 2 + 1 != _ROLE_KIND[sid]:
        raise DecodeError("sender", f"id {sid} with kind {kind}")
    sender = SENDER_NAMES[sid]
    if expect is not None and sender != expect:
        raise DecodeError("sender", f"{sender} on {expect}'s stream")
    if kind != kind_of(sender, scheme):
        other = scheme_of_kind(kind)
        runs = f"the {other} scheme" if other else "a scheme not loaded here"
        raise DecodeError("kind", f"{kind}: {sender} runs {runs}, this node {registry.get(scheme).name}")
    size = message_size(sender, scheme)
    if len(buf) != size:
        raise DecodeError("size", f"{len(buf)} bytes, {sender}'s messages are {size}")
    v = np.frombuffer(buf, dtype="<f8", offset=HEADER.size)
    if limits is None:
        if not np.isfinite(v).all():
            raise DecodeError("nonfinite", "NaN or infinite field")
    else:
        i = first_beyond(v, limits[sender])          # one compare: beyond a limit, or NaN
        if i >= 0:
            if not np.isfinite(v).all():
                raise DecodeError("nonfinite", "NaN or infinite field")
            raise DecodeError(f"absurd_{layout(sender, scheme).limits[i]}", f"value {i} = {v[i]:.3g}")
    return Decoded(sender, seq, t_ns, v, scheme)
