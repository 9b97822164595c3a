#!/usr/bin/env python
"""The cost of security (docs/security.md) on this machine, per message and at start-up.

1. Per message, in one process (median of repeated timings, ns): the codec's encode + decode
   of a master state message (the baseline: what every message costs anyway), the password
   mode's tag (keyed BLAKE2b, 16 bytes) made and checked, the admission rule's check, the
   parse of a control message.
2. Per message over Zenoh, two processes on loopback, a publisher paced at 1 kHz like a node
   and a subscriber that does what the node's callback does (check the tag in password mode):
   one-way latency p50/p99 for security none (baseline), password (login + tags) and mtls
   (TLS + access rules).
3. Start-up: making the credentials (key file; CA and three certificates), and opening two
   sessions until they are linked, per mode (baseline: none).

Prints a table with every figure as a ratio to its baseline; --json writes them.
    python scripts/bench_security.py [--messages 3000] [--json out.json]
Hold the heavy-run lock: flock /tmp/dualtele-heavy.lock python scripts/bench_security.py
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import zenoh

from dualtele.transport.ports import free_base_port

MODES = ("none", "password", "mtls")
SECRET = b"b" * 32


def per_call_ns(fn, number: int = 20000, repeat: int = 7) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e9


def micro() -> dict:
    from dualtele.messages.codec import decode, encode
    from dualtele.transport import ctl
    from dualtele.messages.admission import Accepted, AdmissionRule
    from dualtele.transport.security import Tagger

    p = encode("m1", 1000, 999_000_000, np.zeros(10))
    t = Tagger(SECRET)
    key = "dualtele/bench/state/m1"
    tag = t.tag("m1", key, p)
    rule = AdmissionRule(1_000_000, 100_000_000, 1_000_000_000)
    last = Accepted(999, 998_500_000, 998_000_000)
    body = ctl.encode({"from": "slave", "kind": "diverged", "reason": "x" * 60, "run": "0" * 32, "t_ns": 10**9})
    return {
        "codec_encode_decode_ns": per_call_ns(lambda: decode(encode("m1", 1000, 999_000_000, np.zeros(10)))),
        "tag_make_ns": per_call_ns(lambda: t.tag("m1", key, p)),
        "tag_check_ns": per_call_ns(lambda: t.check("m1", key, p, tag)),
        "admission_check_ns": per_call_ns(lambda: rule.check(1000, 999_000_000, 999_300_000,
                                                             Accepted(last.seq, last.arrival_ns, last.t_send_ns))),
        "ctl_parse_ns": per_call_ns(lambda: ctl.parse("ctl/stop/m1", body.replace(b"slave", b"m1")), number=5000),
        "message_bytes": len(p),
    }


def session_config(mode: str, role: str, port: int, work: Path) -> zenoh.Config:
    """Two bench sessions a (listens) and b (connects), as two nodes of a run would be set up."""
    from dualtele.transport import security
    node = "m1" if role == "pub" else "slave"
    proto = "tls" if mode == "mtls" else "tcp"
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    ep = f'["{proto}/127.0.0.1:{port}"]'
    c.insert_json5("listen/endpoints" if role == "pub" else "connect/endpoints", ep)
    if mode == "password":
        c.insert_json5("transport/auth/usrpwd", json.dumps(security.usrpwd_settings(SECRET, node, [])))
    elif mode == "mtls":
        creds = security.Credentials("mtls", certs=work / "certs")
        c.insert_json5("transport/link/tls", json.dumps(security.tls_settings(creds, node)))
        c.insert_json5("access_control", json.dumps(security.access_rules("dualtele/bench")))
    return c


def subscriber(mode: str, port: int, work: Path, n: int) -> None:
    from dualtele.transport.security import Tagger
    t = Tagger(SECRET)
    key = "dualtele/bench/state/m1"
    lat, bad = [], [0]
    s = zenoh.open(session_config(mode, "sub", port, work))

    def cb(sample):
        now = time.monotonic_ns()
        p = sample.payload.to_bytes()
        if mode == "password":
            a = sample.attachment
            if not t.check("m1", key, p, None if a is None else a.to_bytes()):
                bad[0] += 1
                return
        lat.append(now - int.from_bytes(p[16:24], "little"))
    sub = s.declare_subscriber(key, cb)
    print("ready", flush=True)
    end = time.monotonic() + 60
    while len(lat) < n and time.monotonic() < end:
        time.sleep(0.05)
    sub.undeclare()
    s.close()
    print(json.dumps({"lat_ns": lat, "bad": bad[0]}), flush=True)


def latency(mode: str, work: Path, n: int) -> dict:
    from dualtele.transport.security import Tagger
    port = free_base_port()
    sub = subprocess.Popen([sys.executable, __file__, "--sub", mode, str(port), str(work), str(n)],
                           stdout=subprocess.PIPE, text=True)
    s = zenoh.open(session_config(mode, "pub", port, work))
    try:
        assert sub.stdout.readline().strip() == "ready"
        end = time.monotonic() + 20
        while not list(s.info.peers_zid()) and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(0.3)
        key = "dualtele/bench/state/m1"
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                  priority=zenoh.Priority.REAL_TIME, reliability=zenoh.Reliability.BEST_EFFORT)
        t = Tagger(SECRET)
        body = bytearray(104)
        put_ns = []
        t_next = time.monotonic_ns()
        for k in range(n + 200):          # a few extra: best effort may drop one
            t_next += 1_000_000
            while time.monotonic_ns() < t_next:
                pass
            body[16:24] = time.monotonic_ns().to_bytes(8, "little")
            p = bytes(body)
            t0 = time.perf_counter_ns()
            if mode == "password":
                pub.put(p, attachment=t.tag("m1", key, p))
            else:
                pub.put(p)
            put_ns.append(time.perf_counter_ns() - t0)
        out = json.loads(sub.communicate(timeout=60)[0].strip().splitlines()[-1])
        pub.undeclare()
    finally:
        s.close()
        if sub.poll() is None:
            sub.kill()
    lat = np.asarray(out["lat_ns"], float) / 1e3
    return {"lat_p50_us": float(np.percentile(lat, 50)), "lat_p99_us": float(np.percentile(lat, 99)),
            "put_p50_us": float(np.percentile(put_ns, 50) / 1e3), "received": int(lat.size), "bad": out["bad"]}


def interleaved(work: Path, n: int, rounds: int) -> dict:
    """Each mode `rounds` times, the modes interleaved (host load drifts); medians over rounds."""
    runs = {m: [] for m in MODES}
    for _ in range(rounds):
        for m in MODES:
            runs[m].append(latency(m, work, n))
    return {m: {**{k: float(np.median([r[k] for r in rs])) for k in rs[0]}, "rounds": rs} for m, rs in runs.items()}


def startup(mode: str, work: Path, repeat: int = 9) -> dict:
    """A listening session, then one that connects: opened and linked (zenoh.open returns
    once the connect endpoints are linked), median over `repeat`."""
    took = []
    for _ in range(repeat):
        port = free_base_port()
        t0 = time.perf_counter()
        a = zenoh.open(session_config(mode, "pub", port, work))
        b = zenoh.open(session_config(mode, "sub", port, work))
        while not list(b.info.peers_zid()) and time.perf_counter() - t0 < 20:
            time.sleep(0.0005)
        took.append(time.perf_counter() - t0)
        b.close()
        a.close()
    return {"open_link_ms": 1e3 * float(np.median(took))}


def credentials(work: Path) -> dict:
    from dualtele.transport.certs import make_certs
    from dualtele.transport.security import write_key_file
    t0 = time.perf_counter()
    for i in range(20):
        write_key_file(work / f"k{i}.json")
    t1 = time.perf_counter()
    for i in range(5):
        make_certs(work / f"c{i}")
    t2 = time.perf_counter()
    return {"key_file_ms": (t1 - t0) / 20 * 1e3, "certs_ms": (t2 - t1) / 5 * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the latency runs")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--sub", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.sub:
        return subscriber(a.sub[0], int(a.sub[1]), Path(a.sub[2]), int(a.sub[3]))
    from dualtele.transport.certs import make_certs
    work = Path(tempfile.mkdtemp(prefix="dualtele-bench-sec-"))
    try:
        make_certs(work / "certs")
        res = {"micro": micro(), "credentials": credentials(work),
               "latency": interleaved(work, a.messages, a.rounds),
               "startup": {m: startup(m, work) for m in MODES}}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    mi = res["micro"]
    base = mi["codec_encode_decode_ns"]
    print(f"per message, in process (baseline: codec encode+decode {base:.0f} ns, {mi['message_bytes']} B)")
    for k in ("tag_make_ns", "tag_check_ns", "admission_check_ns", "ctl_parse_ns"):
        print(f"  {k[:-3]:<18} {mi[k]:7.0f} ns  x{mi[k] / base:5.2f}")
    L = res["latency"]
    print(f"one-way over Zenoh, 2 processes, 1 kHz, {a.messages} messages, median of {a.rounds} "
          f"interleaved rounds (baseline: none)")
    for m in MODES:
        r = L[m]
        print(f"  {m:<9} p50 {r['lat_p50_us']:7.1f} us (x{r['lat_p50_us'] / L['none']['lat_p50_us']:4.2f})  "
              f"p99 {r['lat_p99_us']:7.1f} us (x{r['lat_p99_us'] / L['none']['lat_p99_us']:4.2f})  "
              f"put p50 {r['put_p50_us']:5.1f} us (x{r['put_p50_us'] / L['none']['put_p50_us']:4.2f})  "
              f"received {r['received']}, bad tags {r['bad']}")
    S, C = res["startup"], res["credentials"]
    print(f"start-up: key file {C['key_file_ms']:.2f} ms, CA + 3 certificates {C['certs_ms']:.1f} ms")
    for m in MODES:
        r = S[m]
        print(f"  {m:<9} two sessions opened and linked {r['open_link_ms']:6.2f} ms "
              f"(x{r['open_link_ms'] / S['none']['open_link_ms']:4.2f})")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
