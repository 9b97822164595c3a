"""Magnitude limits of received messages, one vector per sender, from the declaration.

The codec rejects what is malformed (size, magic, version, kind, sender, NaN/inf). With a
sender's limit vector it also rejects what is well formed but absurd: a value whose magnitude
lies beyond the `safety` block's limit of its kind (topology.py names each sent signal's
kind). Each rejection has its own reason code (`absurd_position`, ...), so the inbox's
per-reason drop counters say which limit was hit. The check is one compiled pass.
"""

from __future__ import annotations

import numpy as np

from dualtele.blocks import Block, Field
from dualtele.jit import kernel
from dualtele.messages.admission import PLAUSIBLE, plausible
from dualtele.messages.admission import REASONS as RULE_REASONS
from dualtele.topology import LIMIT_KINDS, NODES, layout

LIMIT_REASONS = tuple(f"absurd_{k}" for k in LIMIT_KINDS)


@kernel
def first_beyond(v, lim):
    """Index of the first value not within its limit (a NaN is not), or -1."""
    for i in range(v.shape[0]):
        if not abs(v[i]) <= lim[i]:
            return i
    return -1


def limit_vectors(s, scheme: str = "paper") -> dict[str, np.ndarray]:
    """Per sender: the limit of each payload value, from a `Safety` config block (a value
    declared without a limit kind, a baseline's wave or energy, is checked for finiteness only)."""
    limit = {"position": s.max_position, "velocity": s.max_velocity,
             "acceleration": s.max_acceleration, "force": s.max_force, None: np.inf}
    return {n: np.array([limit[k] for k in layout(n, scheme).limits]) for n in NODES}


def make_validator(s, scheme: str = "paper"):
    """decoded message -> reason | None (the check the codec runs given `limit_vectors`)."""
    lims = limit_vectors(s, scheme)

    def validate(m) -> str | None:
        i = first_beyond(m.values, lims[m.sender])
        if i < 0:
            return None
        kind = layout(m.sender, scheme).limits[i]
        return "nonfinite" if kind is None else f"absurd_{kind}"
    return validate


# admit's verdicts (and the admission rule's, messages/admission.py)
ADMITTED, CHECK, TIMESTAMP, DUPLICATE, REORDERED = 0, 1, 2, 3, 4
VERDICTS = {TIMESTAMP: "timestamp", DUPLICATE: "duplicate", REORDERED: "reordered", **RULE_REASONS}
ADMISSION_STATE = Block("admission state", (   # a channel's newest accepted message (int64)
    Field("seq", 1, "-", "its sequence number (uint64)"),
    Field("stamp", 1, "ns", "its send stamp"),
    Field("release", 1, "ns", "its release"),
    Field("arrival", 1, "ns", "its arrival"),
))
ADM = ADMISSION_STATE.at


@kernel
def admit(buf, prefix, lim, state, release_ns, arrival_ns, window_ns, rule, block):
    """`admit_bytes` for a bytes object."""
    return admit_bytes(np.frombuffer(buf, np.uint8), prefix, lim, state, release_ns, arrival_ns, window_ns, rule,
                       block)


@kernel
def admit_bytes(b, prefix, lim, state, release_ns, arrival_ns, window_ns, rule, block):
    """One released message from a peer, in one compiled pass: the header's fixed bytes
    (magic, version, kind, sender, reserved: `prefix`), the size, every value within its
    limit, a sane send stamp (within window_ns of the release), the admission rule (when
    rule[0] > 0: arrival_ns is the receiver's clock at its arrival), a sequence number above
    the newest accepted. Admitted: `state` (ADMISSION_STATE: the newest's seq as u64 bits, send stamp,
    release, arrival) and `block` ([seq, payload...]) take the message. CHECK: header, size
    or values are off (the codec then names the reason). `b`: the message's bytes (uint8)."""
    n = lim.shape[0]
    if b.shape[0] != 24 + 8 * n:
        return CHECK
    for i in range(8):
        if b[i] != prefix[i]:
            return CHECK
    v = b[24:].view(np.float64)
    for i in range(n):
        if not abs(v[i]) <= lim[i]:
            return CHECK
    seq = b[8:16].view(np.uint64)[0]
    t_send = b[16:24].view(np.int64)[0]
    age = release_ns - t_send
    if age < -window_ns or age > window_ns:
        return TIMESTAMP
    last = state.view(np.uint64)[ADM.seq]
    if rule[0] > 0:
        verdict = plausible(seq, t_send, arrival_ns, last, state[ADM.arrival], state[ADM.stamp], rule)
        if verdict != PLAUSIBLE:
            return verdict
    if seq <= last:
        return DUPLICATE if seq == last else REORDERED
    state.view(np.uint64)[ADM.seq] = seq
    state[ADM.stamp] = t_send
    state[ADM.release] = release_ns
    state[ADM.arrival] = arrival_ns
    block[0] = seq
    block[1:] = v
    return ADMITTED
