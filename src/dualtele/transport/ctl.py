"""Control messages of the start agreement and the stop, parsed strictly.

Keys (under ``dualtele/<session_id>/``), each naming its one legitimate sender, so that the
access rules of `security: mtls` and the message tags of `security: password` bind a message
to its sender:

    ctl/ready/slave     {"from", "hash", "nonce"}                          the slave, before the start
    ctl/ready/<m1|m2>   {"from", "hash", "nonce", "slave_nonces"}          masters, before the start
    ctl/start           {"from": "slave", "epoch_ns", "remaining_ns", "boot_id", "hash",
                         "nonce", "m1", "m2"}                              the slave
    ctl/stop/<node>     {"from", "kind", "reason", "run", "t_ns"}           any node, during the run
    ctl/done/<node>     {"from", "run"}                                    any node, at its finish

The run binding (docs/security.md, "replay across runs"): each node draws a fresh random
nonce when it starts. The slave announces its own (`ready/slave`); a master's `ready` carries
its nonce and echoes the slave's (the last MAX_ECHO announced: a replayed announcement cannot
displace the genuine one); the slave's start echoes both masters' nonces. Each side
believes only what echoes its own current nonce, so nothing recorded in an earlier run
(same secret, same session id) takes part in a start. The run id is a hash of the three
nonces (`run_id`); every stop and finish names it, a stop also its sender's experiment
time, and with `security: password` every later tag is made with a key of that run.

`parse(key, payload)` returns a `Ctl` or raises `CtlRejected` with a reason code (counted by
the bus): ``size`` (over MAX_BYTES), ``json`` (not JSON, or nested too deeply), ``key``
(unknown key), ``sender`` (`from` is not the key's sender), ``field`` (a missing field, a
wrong type, a value out of range). Pure: the start's time window is checked by the caller,
who has the clock (`start_window`).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass

from dualtele.topology import NODES

MAX_BYTES = 1024
MAX_REASON = 400
HASH = re.compile(r"^[0-9a-f]{16}$")
NONCE = re.compile(r"^[0-9a-f]{32}$")      # 16 random bytes; a run id has the same shape
MAX_ECHO = 4                               # slave nonces a master's ready echoes
KIND = re.compile(r"^[a-z_]{1,32}$")
I64 = 2**63


class CtlRejected(ValueError):
    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Ctl:
    kind: str          # ready, start, stop, done
    sender: str
    body: dict


def sender_of(key: str) -> tuple[str, str]:
    """(kind, sender) named by a control key relative to the session prefix."""
    parts = key.split("/")
    if len(parts) == 2 and parts == ["ctl", "start"]:
        return "start", "slave"
    if len(parts) == 3 and parts[0] == "ctl" and parts[1] in ("ready", "stop", "done") and parts[2] in NODES:
        return parts[1], parts[2]
    raise CtlRejected("key", key)


def _int(body: dict, name: str, lo: int = -I64, hi: int = I64 - 1) -> int:
    v = body.get(name)
    if type(v) is not int or not lo <= v <= hi:
        raise CtlRejected("field", f"{name} must be an integer in [{lo}, {hi}]")
    return v


def _str(body: dict, name: str, pattern: re.Pattern | None = None, max_len: int = 64) -> str:
    v = body.get(name)
    if not isinstance(v, str) or len(v) > max_len or (pattern is not None and not pattern.match(v)):
        raise CtlRejected("field", f"{name} must be a string" + (f" matching {pattern.pattern}" if pattern else ""))
    return v


def parse(key: str, payload: bytes, start_lead_ns: int | None = None) -> Ctl:
    kind, sender = sender_of(key)
    if len(payload) > MAX_BYTES:
        raise CtlRejected("size", f"{len(payload)} bytes")
    try:
        body = json.loads(payload)
    except (ValueError, RecursionError) as e:         # RecursionError: absurd nesting
        raise CtlRejected("json", type(e).__name__) from None
    if not isinstance(body, dict):
        raise CtlRejected("json", "not an object")
    if body.get("from") != sender:
        raise CtlRejected("sender", f"{body.get('from')!r} on {key}")
    if kind == "ready":
        _str(body, "hash", HASH)
        _str(body, "nonce", NONCE)
        if sender != "slave":
            echo = body.get("slave_nonces")
            if not isinstance(echo, list) or not 1 <= len(echo) <= MAX_ECHO or not all(
                    isinstance(n, str) and NONCE.match(n) for n in echo):
                raise CtlRejected("field", f"slave_nonces must be 1 to {MAX_ECHO} nonces")
    elif kind == "start":
        _str(body, "hash", HASH)
        _str(body, "boot_id")
        _int(body, "epoch_ns", 0)
        hi = I64 - 1 if start_lead_ns is None else start_lead_ns + 1_000_000_000
        _int(body, "remaining_ns", -1_000_000_000, hi)
        for n in ("nonce", "m1", "m2"):
            _str(body, n, NONCE)
    elif kind == "stop":
        _str(body, "kind", KIND)
        reason = _str(body, "reason", max_len=MAX_REASON)
        _str(body, "run", NONCE)
        _int(body, "t_ns")
        body = {**body, "reason": "".join(c if c.isprintable() else "?" for c in reason)}
    elif kind == "done":
        _str(body, "run", NONCE)
    return Ctl(kind, sender, body)


def start_window(epoch_ns: int, now_ns: int, start_lead_ns: int) -> bool:
    """A start on this host's clock is plausible if t = 0 lies between 0.2 s ago and the start
    lead plus 1 s ahead (the slave announces it start_lead ahead and repeats it until then)."""
    return -200_000_000 <= epoch_ns - now_ns <= start_lead_ns + 1_000_000_000


def run_id(slave_nonce: str, m1_nonce: str, m2_nonce: str) -> str:
    """The run's identity: a hash of the three nodes' fresh nonces of this start."""
    return hashlib.sha256(f"dualtele/run/{slave_nonce}/{m1_nonce}/{m2_nonce}".encode()).hexdigest()[:32]


def stop_time_ok(t_ns: int, now_t_ns: int, lead_ns: int, ahead_ns: int) -> bool:
    """A stop's time (its sender's experiment time) lies within this run: not before the start
    agreement (t = -start_lead, with 1 s to spare) and not ahead of our own clock by more than
    `ahead_ns` (safety.future_stamp: the clock offset between hosts)."""
    return -(lead_ns + 1_000_000_000) <= t_ns <= now_t_ns + ahead_ns


def encode(body: dict) -> bytes:
    return json.dumps(body, separators=(",", ":")).encode()
