"""The one wire format (version 1), used by the in-memory bus and the Zenoh transport alike.

Layout, little endian: header `<4sBBBBQq` = magic b"DTEL", version, kind, sender id, reserved
(0), sequence number (u64), send time in ns (i64); then the payload as float64 values, a fixed
count per kind. `decode` checks size, magic, version, the reserved byte, kind, sender and finiteness and raises
`DecodeError` with a reason code (used for per-reason drop counters).
"""

from __future__ import annotations

import struct

import numpy as np

from dualtele.messages.types import MasterState, Message, SlaveState

MAGIC = b"DTEL"
VERSION = 1
HEADER = struct.Struct("<4sBBBBQq")
KIND_MASTER, KIND_SLAVE = 1, 2
SENDER_IDS = {"m1": 1, "m2": 2, "slave": 3}
SENDER_NAMES = {v: k for k, v in SENDER_IDS.items()}
_N = {KIND_MASTER: 10, KIND_SLAVE: 6}
SIZES = {k: HEADER.size + 8 * n for k, n in _N.items()}
_KIND_OF_SENDER = {1: KIND_MASTER, 2: KIND_MASTER, 3: KIND_SLAVE}


class DecodeError(ValueError):
    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def encode(m: Message) -> bytes:
    if isinstance(m, MasterState):
        kind = KIND_MASTER
        vals = np.concatenate([m.x, m.xd, m.acc, m.a_model, m.f_h])
    else:
        kind = KIND_SLAVE
        vals = np.concatenate([m.x, m.xd, m.f_e])
    return HEADER.pack(MAGIC, VERSION, kind, SENDER_IDS[m.sender], 0, m.seq, m.t_send_ns) + \
        vals.astype("<f8", copy=False).tobytes()


def decode(buf: bytes | bytearray | memoryview) -> Message:
    if not isinstance(buf, bytes):
        buf = bytes(buf)
    if len(buf) < HEADER.size:
        raise DecodeError("size", f"{len(buf)} bytes, header needs {HEADER.size}")
    magic, ver, kind, sid, reserved, seq, t_ns = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise DecodeError("magic", repr(magic))
    if ver != VERSION:
        raise DecodeError("version", f"got {ver}, speak {VERSION}")
    if reserved != 0:                        # version 1 writes 0: anything else is not ours
        raise DecodeError("reserved", str(reserved))
    if kind not in _N:
        raise DecodeError("kind", str(kind))
    if sid not in SENDER_NAMES or _KIND_OF_SENDER[sid] != kind:
        raise DecodeError("sender", f"id {sid} with kind {kind}")
    if len(buf) != SIZES[kind]:
        raise DecodeError("size", f"{len(buf)} bytes, kind {kind} is {SIZES[kind]}")
    v = np.frombuffer(buf, dtype="<f8", offset=HEADER.size)
    if not np.isfinite(v).all():     # exact and silent (a summing shortcut warns on overflow)
        raise DecodeError("nonfinite", "NaN or infinite field")
    sender = SENDER_NAMES[sid]
    if kind == KIND_MASTER:
        return MasterState(sender, seq, t_ns, v[0:2], v[2:4], v[4:6], v[6:8], v[8:10])
    return SlaveState(sender, seq, t_ns, v[0:2], v[2:4], v[4:6])
