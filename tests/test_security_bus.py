"""Credentials, tags and strict control messages, without processes (issue 12, section 1):
key files, certificates, the per-message tags checked in the bus callbacks, and every kind of
malformed or forged control message the callbacks must count and survive."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading

import numpy as np
import pytest

from dualtele.config import ConfigError, load_config
from dualtele.messages.codec import encode
from dualtele.topology import payload_size
from dualtele.runtime.loop import make_inbox
from dualtele.transport import ctl
from dualtele.transport.certs import check_node_certs, make_certs
from dualtele.transport.security import Credentials, Tagger, read_key_file, write_key_file
from dualtele.transport.zenoh_bus import ZenohBus
from dualtele.transport.zenoh_config import listen_endpoints, zenoh_config
from mp_helpers import SMOKE

H = "0123456789abcdef"


class Bytes:
    def __init__(self, b: bytes):
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class Sample:
    def __init__(self, key: str, payload: bytes, attachment: bytes | None = None):
        self.key_expr = key
        self.payload = Bytes(payload)
        self.attachment = None if attachment is None else Bytes(attachment)


RUN = "0123456789abcdef0123456789abcdef"


def bus(node="slave", *overrides, secret=b"s" * 32, epoch_ns=0):
    """A bus in a run (id RUN) that started at `epoch_ns` on the monotonic clock."""
    cfg = load_config(SMOKE, ["transport.session_id=unit", *overrides])
    b = ZenohBus(cfg, node, make_inbox(cfg, node))
    if secret is not None:
        b.tagger = Tagger(secret)
    b.begin_run(RUN, epoch_ns)
    return b


def run_att(b, sender, key, payload, run=RUN, secret=b"s" * 32) -> bytes:
    """A state attachment as a node of run `run` makes it: the run id, then the run key's tag."""
    return bytes.fromhex(run) + Tagger(secret).for_run(run).tag(sender, key, payload)


def state_msg(sender="m1", seq=1, t=0) -> bytes:
    return encode(sender, seq, t, np.zeros(payload_size(sender)))


# ---------------------------------------------------------------- tags
def test_a_state_message_needs_the_senders_tag_for_its_key():
    b = bus()
    key = "dualtele/unit/state/m1"
    p = state_msg()
    good = run_att(b, "m1", key, p)
    rid = bytes.fromhex(RUN)
    cb = b._state_cb("m1")
    cb(Sample(key, p, None))                                      # no tag
    cb(Sample(key, p, rid + b"\0" * 16))                          # a wrong one
    cb(Sample(key, p, run_att(b, "m2", key, p)))                   # m2's key: m2 cannot speak for m1
    cb(Sample(key, p, run_att(b, "m1", "dualtele/unit/state/m2", p)))   # made for another key
    cb(Sample(key, p, run_att(b, "m1", key, p, secret=b"x" * 32)))      # another key file's secret
    cb(Sample(key, p, rid + b.tagger.tag("m1", key, p)))          # the key file's key, not the run's
    assert b.counters.rejected["state_tag"] == 6 and b.inbox.channels["m1"].received == 0
    cb(Sample(key, p, good))
    assert b.inbox.channels["m1"].received == 1


def test_a_state_message_of_another_run_is_dropped_as_such():
    """Replay across runs: the same key file, the message and its tag as recorded in another
    run. Dropped as `state_run` (its run id is not ours), and said once in the log."""
    lines = []
    b = bus()
    b.log = lines.append
    key = "dualtele/unit/state/m1"
    p = state_msg(seq=5)
    old = "f" * 32
    cb = b._state_cb("m1")
    for _ in range(3):
        cb(Sample(key, p, run_att(b, "m1", key, p, run=old)))
    assert b.counters.rejected["state_run"] == 3 and b.inbox.channels["m1"].received == 0
    assert len(lines) == 1 and "another run" in lines[0] and "state_run" in lines[0]
    # its run id swapped for ours: the tag (made with the old run's key) no longer checks
    cb(Sample(key, p, bytes.fromhex(RUN) + run_att(b, "m1", key, p, run=old)[16:]))
    assert b.counters.rejected["state_tag"] == 1 and b.inbox.channels["m1"].received == 0


def test_tags_are_bound_to_the_payload():
    t = Tagger(b"k" * 32)
    p = state_msg(seq=7)
    tag = t.tag("m1", "k/state/m1", p)
    assert len(tag) == 16 and t.check("m1", "k/state/m1", p, tag)
    assert not t.check("m1", "k/state/m1", state_msg(seq=8), tag)


def stop_body(run=RUN, t_ns=0, sender="slave") -> bytes:
    return ctl.encode({"from": sender, "kind": "diverged", "reason": "forged", "run": run, "t_ns": t_ns})


def test_control_messages_need_tags_too():
    import time
    b = bus("m1", epoch_ns=time.monotonic_ns())
    key = "dualtele/unit/ctl/stop/slave"
    body = stop_body()
    run_tags = b.tagger.for_run(RUN)
    b._ctl_cb(Sample(key, body))
    b._ctl_cb(Sample(key, body, run_tags.tag("m2", key, body)))     # m2 cannot stop in the slave's name
    b._ctl_cb(Sample(key, body, b.tagger.tag("slave", key, body)))  # the key file's key, not the run's
    assert b.stop_request is None and b.counters.rejected["ctl_tag"] == 3
    b._ctl_cb(Sample(key, body, run_tags.tag("slave", key, body)))
    assert b.stop_request["reason"] == "forged"


def test_a_stop_or_finish_of_another_run_or_time_is_dropped():
    """A stop names its run and its time: one recorded in another run (same key file), one
    stamped before the run or far ahead of our clock, is dropped and counted; so is a finish
    of another run (it would make a later loss of that peer look like a clean end)."""
    import time
    b = bus("m1", secret=None, epoch_ns=time.monotonic_ns())        # the checks hold in every mode
    key = "dualtele/unit/ctl/stop/slave"
    b._ctl_cb(Sample(key, stop_body(run="e" * 32)))
    b._ctl_cb(Sample(key, stop_body(t_ns=-3600 * 10**9)))
    b._ctl_cb(Sample(key, stop_body(t_ns=3600 * 10**9)))
    b._ctl_cb(Sample("dualtele/unit/ctl/done/slave", ctl.encode({"from": "slave", "run": "e" * 32})))
    r = b.counters.rejected
    assert r["ctl_run"] == 2 and r["ctl_time"] == 2 and b.stop_request is None and b.done == set()
    b._ctl_cb(Sample(key, stop_body(t_ns=0)))
    b._ctl_cb(Sample("dualtele/unit/ctl/done/slave", ctl.encode({"from": "slave", "run": RUN})))
    assert b.stop_request["reason"] == "forged" and b.done == {"slave"}


def test_the_start_takes_only_messages_that_echo_our_nonce():
    """The start agreement: the slave believes a master's ready only if it echoes the slave's
    own nonce, a master a start only if it echoes the master's: one recorded in an earlier
    start (same key file) echoes an old nonce and is dropped (`ctl_run`)."""
    s, m = bus("slave", secret=None), bus("m1", secret=None)
    for x in (s, m):
        x.run_id = x.epoch_ns = None
    old = "a" * 32
    ready = lambda echo: ctl.encode({"from": "m1", "hash": H, "nonce": m.nonce, "slave_nonces": [echo]})
    s._ctl_cb(Sample("dualtele/unit/ctl/ready/m1", ready(old)))
    assert s.ready_hash == {} and s.counters.rejected["ctl_run"] == 1
    s._ctl_cb(Sample("dualtele/unit/ctl/ready/m1", ready(s.nonce)))
    assert s.ready_hash == {"m1": H} and s.ready_nonce == {"m1": m.nonce}
    start = lambda echo: ctl.encode({"from": "slave", "epoch_ns": 5, "remaining_ns": 1, "boot_id": "b", "hash": H,
                                     "nonce": s.nonce, "m1": echo, "m2": old})
    m._ctl_cb(Sample("dualtele/unit/ctl/start", start(old)))
    assert m.starts == [] and m.counters.rejected["ctl_run"] == 1
    m._ctl_cb(Sample("dualtele/unit/ctl/start", start(m.nonce)))
    assert len(m.starts) == 1
    hello = lambda n: Sample("dualtele/unit/ctl/ready/slave", ctl.encode({"from": "slave", "hash": H, "nonce": n}))
    m._ctl_cb(hello(s.nonce))
    for _ in range(3):
        m._ctl_cb(hello(old))         # an old announcement, replayed, does not displace the genuine one
    assert m.slave_nonces == [s.nonce, old]
    assert ctl.run_id(s.nonce, m.nonce, old) != ctl.run_id(s.nonce, old, m.nonce)


# ---------------------------------------------------------------- strict control messages
@pytest.mark.parametrize("key,body,reason", [
    ("ctl/start", b"[" * 50_000 + b"]" * 50_000, "size"),
    ("ctl/start", b"[" * 500 + b"]" * 500, "json"),         # deep nesting within the size limit
    ("ctl/start", b"\xff\xfe", "json"),
    ("ctl/start", b"[1, 2]", "json"),
    ("ctl/start", json.dumps({"from": "m1", "epoch_ns": 1, "remaining_ns": 1, "boot_id": "b", "hash": H}), "sender"),
    ("ctl/start", json.dumps({"from": "slave", "epoch_ns": 1, "remaining_ns": 1, "boot_id": "b", "hash": 12}), "field"),
    ("ctl/start", json.dumps({"from": "slave", "epoch_ns": "1", "remaining_ns": 1, "boot_id": "b", "hash": H}), "field"),
    ("ctl/start", json.dumps({"from": "slave", "epoch_ns": 1, "remaining_ns": 3600 * 10**9, "boot_id": "b",
                              "hash": H}), "field"),
    ("ctl/start", json.dumps({"from": "slave", "epoch_ns": 1.5, "remaining_ns": 1, "boot_id": "b", "hash": H}), "field"),
    ("ctl/start", json.dumps({"from": "slave", "epoch_ns": True, "remaining_ns": 1, "boot_id": "b", "hash": H}), "field"),
    ("ctl/ready/m1", json.dumps({"from": "m1", "hash": "ZZ"}), "field"),
    ("ctl/ready/slave", json.dumps({"from": "slave", "hash": H}), "field"),            # no nonce
    ("ctl/ready/m1", json.dumps({"from": "m1", "hash": H, "nonce": "a" * 32}), "field"),  # echoes none
    ("ctl/stop/m1", json.dumps({"from": "m1", "kind": "signal", "reason": "x"}), "field"),   # no run, no time
    ("ctl/done/m1", json.dumps({"from": "m1"}), "field"),                                 # no run
    ("ctl/ready/m2", json.dumps({"from": "m1", "hash": H}), "sender"),
    ("ctl/stop", json.dumps({"from": "m1", "kind": "diverged", "reason": "x"}), "key"),
    ("ctl/stop/m1", json.dumps({"from": "m1", "kind": "Diverged!", "reason": "x"}), "field"),
    ("ctl/stop/m1", json.dumps({"from": "m1", "kind": "diverged", "reason": ["x"]}), "field"),
    ("ctl/stop/m1", json.dumps({"from": "m1", "kind": "diverged", "reason": "x" * 600}), "field"),
    ("ctl/done/m9", json.dumps({"from": "m9"}), "key"),
    ("ctl/other", b"{}", "key"),
])
def test_malformed_control_messages_are_refused_with_a_reason(key, body, reason):
    body = body.encode() if isinstance(body, str) else body
    with pytest.raises(ctl.CtlRejected) as e:
        ctl.parse(key, body, start_lead_ns=500_000_000)
    assert e.value.reason == reason


def test_a_good_start_and_stop_parse():
    c = ctl.parse("ctl/start", ctl.encode({"from": "slave", "epoch_ns": 5, "remaining_ns": 400_000_000,
                                           "boot_id": "b", "hash": H, "nonce": RUN, "m1": RUN, "m2": RUN}),
                  500_000_000)
    assert (c.kind, c.sender) == ("start", "slave")
    c = ctl.parse("ctl/stop/m2", ctl.encode({"from": "m2", "kind": "signal", "reason": "a\x1b[2Jb", "run": RUN,
                                             "t_ns": 10}))
    assert c.body["reason"] == "a?[2Jb"          # no terminal escapes into logs and metrics


def test_the_start_window_is_seconds_not_hours():
    lead = 500_000_000
    assert ctl.start_window(10**12 + lead, 10**12, lead)
    assert not ctl.start_window(10**12 + 3600 * 10**9, 10**12, lead)
    assert not ctl.start_window(10**12 - 10**9, 10**12, lead)


def test_the_control_callback_never_raises_and_counts():
    b = bus("m1", secret=None)                     # no tags: the parser alone
    for payload in (b"[" * 100_000 + b"]" * 100_000, b"[" * 500 + b"]" * 500, b"{" * 10, b"\x00" * 10, b"null"):
        b._ctl_cb(Sample("dualtele/unit/ctl/start", payload))
    b._ctl_cb(Sample("dualtele/unit/ctl/stop/m2", b"{}"))
    b._ctl_cb(object())                            # not even a sample: still no exception
    r = b.counters.rejected
    assert r["ctl_size"] == 1 and r["ctl_json"] == 4 and r["ctl_sender"] == 1 and r["ctl_error"] == 1
    assert b.starts == [] and b.stop_request is None


# ---------------------------------------------------------------- key files and certificates
def test_key_file_is_private_and_made_once_by_concurrent_creators(tmp_path):
    p = tmp_path / "k" / "keys.json"
    results = []
    ts = [threading.Thread(target=lambda: results.append(write_key_file(p, exist_ok=True))) for _ in range(8)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert results.count(True) == 1
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert len(read_key_file(p)) == 32
    os.chmod(p, 0o644)
    with pytest.raises(ConfigError, match="readable by other users"):
        read_key_file(p)
    os.chmod(p, 0o600)
    p.write_text("{}")
    with pytest.raises(ConfigError, match="not a dualtele key file"):
        read_key_file(p)
    with pytest.raises(ConfigError, match="keys init"):
        read_key_file(tmp_path / "none.json")


def test_certificates_are_checked_for_their_node(tmp_path):
    make_certs(tmp_path)
    ca, crt, key = check_node_certs(tmp_path, "m2")
    assert crt.name == "m2.pem" and stat.S_IMODE(key.stat().st_mode) == 0o600
    (tmp_path / "m1.pem").write_bytes((tmp_path / "m2.pem").read_bytes())
    with pytest.raises(ConfigError, match="issued to"):
        check_node_certs(tmp_path, "m1")
    with pytest.raises(FileExistsError):
        make_certs(tmp_path)
    (tmp_path / "slave.key").unlink()
    with pytest.raises(ConfigError, match="certs make"):
        check_node_certs(tmp_path, "slave")


def test_session_settings_per_mode(tmp_path):
    cfg = load_config(SMOKE, ["transport.security=mtls", f"transport.certs={tmp_path}"])
    make_certs(tmp_path)
    assert listen_endpoints(cfg.transport, "m1")[0].startswith("tls/")
    zc = json.loads(str(zenoh_config(cfg, "m1")))
    assert zc["access_control"]["enabled"] and zc["access_control"]["default_permission"] == "deny"
    assert zc["transport"]["link"]["tls"]["enable_mtls"] is True
    cfg = load_config(SMOKE, [])
    hold = []
    zc = json.loads(str(zenoh_config(cfg, "m1", Credentials("password", secret=b"s" * 32), hold)))
    usrpwd = zc["transport"]["auth"]["usrpwd"]
    assert usrpwd["user"] == "m1"
    assert usrpwd["dictionary_file"] == f"/proc/self/fd/{hold[0]}"     # a memory file: nothing on disk
    assert open(usrpwd["dictionary_file"]).read().count("\n") == 3
    for fd in hold:
        os.close(fd)
    with pytest.raises(ConfigError, match="certs make"):
        from dualtele.transport.security import certs_path
        certs_path(load_config(SMOKE, ["transport.security=mtls"]))
    with pytest.raises(ConfigError, match="tls/"):
        load_config(SMOKE, ["transport.security=mtls", "transport.connect=[tcp/127.0.0.1:7000]"])


def test_keys_and_certs_commands(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-c", "from dualtele.entry import main; main()", *map(str, args)],
                              capture_output=True, text=True, timeout=60)
    r = cli("keys", "init", tmp_path / "k.json")
    assert r.returncode == 0 and (tmp_path / "k.json").is_file()
    r = cli("keys", "init", tmp_path / "k.json")
    assert r.returncode == 2 and "--force" in r.stderr
    assert cli("keys", "init", "--force", tmp_path / "k.json").returncode == 0
    r = cli("certs", "make", tmp_path / "c")
    assert r.returncode == 0 and (tmp_path / "c" / "slave.key").is_file()
    r = cli("certs", "make", tmp_path / "c")
    assert r.returncode == 2 and "--overwrite" in r.stderr
