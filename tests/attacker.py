"""A hostile local process for the attack tests (tests/test_security_attacks.py): a plain Zenoh
session that replays the attacks of issue 12 against a run. Run as a script with one JSON
argument; prints one JSON line (what it saw) when it ends.

Spec keys: connect / listen (endpoints), prefix (dualtele/<session_id>), hash (the experiment
hash: it can be read off the bus), duration [s], victim (the node to impersonate), tls
({dir, node}: certificate to present), usrpwd ({user, password}), fake_peer (declare that
node's liveliness token and say ready for it), lone_start (forge starts for a waiting node),
record (a file: every state and control sample it sees, with its attachment, is written there
at the end), replay (a file written by `record`: its control messages are sent again from the
start, its state messages once the genuine stream is visible, each with its recorded
attachment: the replay across runs of docs/security.md), stop_file (end early once this path
exists).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import zenoh

from dualtele.messages.codec import encode
from dualtele.topology import payload_size


def session(spec: dict):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(spec.get("listen", [])))
    c.insert_json5("connect/endpoints", json.dumps(spec.get("connect", [])))
    if spec.get("fast_retry"):      # link as soon as the nodes listen (Zenoh's default backs off to seconds)
        c.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 250, "period_increase_factor": 1.5}')
    if "tls" in spec:
        d, n = spec["tls"]["dir"], spec["tls"]["node"]
        c.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": f"{d}/ca.pem", "listen_certificate": f"{d}/{n}.pem",
            "listen_private_key": f"{d}/{n}.key", "connect_certificate": f"{d}/{n}.pem",
            "connect_private_key": f"{d}/{n}.key", "enable_mtls": True, "verify_name_on_connect": False}))
    if "usrpwd" in spec:
        c.insert_json5("transport/auth/usrpwd", json.dumps(spec["usrpwd"]))
    return zenoh.open(c)


def state(sender: str, seq: int, t_ns: int, x: float) -> bytes:
    """A message of `sender` whose measured position (the payload's first value) is x."""
    v = np.zeros(payload_size(sender))
    v[0] = x
    return encode(sender, seq, t_ns, v)


def main(spec: dict) -> dict:
    s = session(spec)
    pre, h = spec["prefix"], spec["hash"]
    victim = spec.get("victim", "m1")
    seen = {"state": 0, "peers_max": 0, "sent": 0}
    latest = {}            # sender -> (seq, t_send) of the genuine stream, when visible
    t_first = []

    def on_state(sample):
        from dualtele.messages.codec import decode
        try:
            m = decode(sample.payload.to_bytes())
        except Exception:
            return
        seen["state"] += 1
        latest[m.sender] = (m.seq, m.t_send_ns)
        if not t_first:
            t_first.append(time.monotonic())

    recorded = []
    run = {}               # what the start it saw says: the run id, as the nodes compute it

    def on_ctl(sample):
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        att = sample.attachment
        if "record" in spec:
            recorded.append({"key": key[len(pre) + 1:], "payload": payload.hex(),
                             "attachment": None if att is None else att.to_bytes().hex()})
        if key.endswith("/ctl/start"):
            try:
                from dualtele.transport.ctl import run_id
                b = json.loads(payload)
                run["id"] = run_id(b["nonce"], b["m1"], b["m2"])
            except Exception:
                pass

    def on_any_state(sample):
        if "record" in spec:
            att = sample.attachment
            recorded.append({"key": str(sample.key_expr)[len(pre) + 1:], "payload": sample.payload.to_bytes().hex(),
                             "attachment": None if att is None else att.to_bytes().hex()})
        on_state(sample)

    subs = [s.declare_subscriber(f"{pre}/state/*", on_any_state, allowed_origin=zenoh.Locality.REMOTE),
            s.declare_subscriber(f"{pre}/ctl/**", on_ctl, allowed_origin=zenoh.Locality.REMOTE)]
    replay = json.loads(open(spec["replay"]).read()) if "replay" in spec else []
    replay_ctl = [r for r in replay if r["key"].startswith("ctl/")]
    replay_state = [r for r in replay if r["key"].startswith("state/")]
    replay_state = replay_state[len(replay_state) // 2:]        # late in the old run: seq numbers ahead

    def put_raw(r):
        try:
            s.put(f"{pre}/{r['key']}", bytes.fromhex(r["payload"]),
                  attachment=None if r["attachment"] is None else bytes.fromhex(r["attachment"]))
            seen["sent"] += 1
        except zenoh.ZError:
            pass
    tokens = []
    if spec.get("fake_peer"):
        tokens.append(s.liveliness().declare_token(f"{pre}/alive/{spec['fake_peer']}"))

    def put(key, payload):
        try:
            s.put(f"{pre}/{key}", payload)
            seen["sent"] += 1
        except zenoh.ZError:
            pass

    t_start = time.monotonic()
    end = t_start + spec["duration"]
    fallback = spec.get("fallback_s", 4.0)     # attack anyway if the genuine stream stays invisible
    nested = b"[" * 100_000 + b"]" * 100_000
    k = 0
    stop_file = spec.get("stop_file")
    while time.monotonic() < end and not (stop_file and os.path.exists(stop_file)):
        now = time.monotonic()
        seen["peers_max"] = max(seen["peers_max"], len(list(s.info.peers_zid())))
        t0 = t_first[0] if t_first else t_start + fallback
        el = now - t0
        if spec.get("fake_peer"):
            put(f"ctl/ready/{spec['fake_peer']}", json.dumps({"from": spec["fake_peer"], "hash": h}))
            put(f"state/{spec['fake_peer']}", state(spec["fake_peer"], k + 1, int(el * 1e9), 0.045))
        if replay:
            if k % 5 == 0:                      # the old run's control messages, the stop among them
                for r in replay_ctl:
                    put_raw(r)
            if t_first and replay_state:        # its state stream, once the genuine one flows
                for r in replay_state[(k * 4) % len(replay_state):][:4]:
                    put_raw(r)
        if spec.get("lone_start"):
            # a string hash (was: ValueError, rc 1); t = 0 one hour ahead (was: SIGINT ignored);
            # a well-formed start while the peers are not alive (was: accepted)
            mono = time.monotonic_ns()
            boot = open("/proc/sys/kernel/random/boot_id").read().strip()
            put("ctl/start", json.dumps({"from": "slave", "epoch_ns": "soon", "remaining_ns": 1, "boot_id": boot,
                                         "hash": h}))
            put("ctl/start", json.dumps({"epoch_ns": mono + 3600 * 10**9, "remaining_ns": 3600 * 10**9,
                                         "boot_id": boot, "hash": h}))
            put("ctl/start", json.dumps({"from": "slave", "epoch_ns": mono + 3600 * 10**9,
                                         "remaining_ns": 3600 * 10**9, "boot_id": boot, "hash": h}))
            put("ctl/start", json.dumps({"from": "slave", "epoch_ns": mono + 300_000_000,
                                         "remaining_ns": 300_000_000, "boot_id": boot, "hash": h}))
            put("ctl/start", nested)
        if el >= 0 and spec.get("run_attacks", True) and not spec.get("lone_start") and not replay \
                and "record" not in spec:
            # impersonation: the victim's key, sequence numbers just ahead of the real ones
            seq, ts = latest.get(victim, (int(el * 100) + 1, int(el * 1e9)))
            put(f"state/{victim}", state(victim, seq + 50, ts + 1_000_000, 0.045))
            if k % 20 == 0:     # huge sequence number, a stamp one hour ahead, malformed control
                put("state/slave", state("slave", 2**64 - 1, int(el * 1e9), 0.0))
                put("state/m2", state("m2", latest.get("m2", (1, 0))[0] + 1, int((el + 3600) * 1e9), 0.0))
                put("ctl/start", json.dumps({"from": "slave", "epoch_ns": "x", "hash": 5}))
                put(f"ctl/stop/{victim}", nested)
            if el > spec.get("stop_after_s", 1.5):     # forged stop, old key and new
                # the run id read off the start it saw, a time read off the victim's stamps
                body = {"from": victim, "kind": "diverged", "reason": "ATTACKER WAS HERE",
                        "run": run.get("id", "0" * 32), "t_ns": latest.get(victim, (0, 0))[1]}
                put("ctl/stop", json.dumps(body))
                put(f"ctl/stop/{victim}", json.dumps(body))
        k += 1
        time.sleep(spec.get("period_s", 0.01))
    for o in tokens + subs:
        o.undeclare()
    s.close()
    if "record" in spec:
        with open(spec["record"], "w") as fh:
            json.dump(recorded, fh)
        seen["recorded"] = len(recorded)
    seen["run_id"] = run.get("id")
    return seen


if __name__ == "__main__":
    print(json.dumps(main(json.loads(sys.argv[1]))), flush=True)
