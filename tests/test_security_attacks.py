"""The attacks of issue 12 replayed against launched runs by a separate hostile process
(tests/attacker.py): impersonation, a fake master, forged stop and start, a future stamp, a
huge sequence number. With the default security (password) and with mtls they fail; with
`security: none` the same attacker does get in (so the harness can fail), and the strict
message checks still count and survive what they can judge without credentials.

Every run is bounded in time and reaps what it started (mp_helpers.nodes)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from dualtele.config import load_config
from dualtele.runtime.launcher import cli_command
from dualtele.transport.certs import make_certs
from dualtele.transport.rendezvous import experiment_hash
from mp_helpers import SMOKE, nodes, read_stats, transport_overrides

pytestmark = pytest.mark.multiprocess
ATTACKER = Path(__file__).with_name("attacker.py")
RUN = ["timing.duration=3.0", "limits.warmup=0.3", "output.figures=false"]


def opt(overrides: list[str], key: str) -> str:
    return next(o.split("=", 1)[1] for o in overrides if o.startswith(key + "="))


def endpoints(overrides, proto="tcp") -> list[str]:
    base = int(opt(overrides, "transport.base_port"))
    return [f"{proto}/127.0.0.1:{base + i}" for i in range(3)]


def spec_for(overrides, **kw) -> dict:
    cfg = load_config(SMOKE, overrides)
    return {"prefix": f"dualtele/{cfg.transport.session_id}", "hash": experiment_hash(cfg), **kw}


def attacker(spec: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ATTACKER), json.dumps(spec)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(p: subprocess.Popen, timeout: float = 30) -> dict:
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert p.returncode == 0, err[-2000:]
    return json.loads(out.strip().splitlines()[-1])


@contextmanager
def attackers_running(specs):
    """The attacker processes for `specs`; whatever is still running when the block ends
    (also on failure) is killed and reaped."""
    procs = [attacker(sp) for sp in specs]
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.communicate()


def outputs_text(out: Path) -> str:
    return "".join(p.read_text(errors="replace") for p in out.glob("*.json"))


def launched_run(tmp_path, tag: str, extra=(), attackers=(), wait_s: float = 60) -> tuple[dict, str, list[dict]]:
    """Start the attackers, then the three nodes; wait for the nodes; return their exit codes,
    their log and what each attacker saw."""
    out = tmp_path / "run"
    ov = transport_overrides(tag) + RUN + list(extra)
    with attackers_running([spec_for(ov, **a(ov)) for a in attackers]) as procs:
        with nodes(out, ov) as la:
            la.start_all()
            codes = la.wait(timeout=wait_s)
            log = "\n".join(la.log)
        seen = [finish(p) for p in procs]
    return codes, log, seen


def everything(ov, **kw) -> dict:
    # fast_retry: linked before the start agreement, so that (with `none`) it reads the run id
    # off the start and its forged stop names the run (docs/security.md, "The run binding")
    return {"connect": endpoints(ov), "duration": 9.0, "victim": "m1", "fast_retry": True, **kw}


@pytest.mark.timeout(120)
def test_attacks_fail_against_the_default_security(tmp_path):
    """security: password (the default; `launch` makes a secret per run). An attacker without
    it, and one with a wrong password, never get a link: the run is untouched."""
    codes, log, seen = launched_run(tmp_path, "att-pw", attackers=[
        lambda ov: everything(ov),
        lambda ov: everything(ov, usrpwd={"user": "m1", "password": "guess"}, victim="m2")])
    out = tmp_path / "run"
    assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
    assert all(s["peers_max"] == 0 and s["state"] == 0 for s in seen), seen
    assert "ATTACKER" not in outputs_text(out)
    st = read_stats(out)
    for n, s in st.items():
        assert s["stop"] is None and s["ticks"] + s["ticks_skipped"] == s["ticks_planned"], (n, s["stop"])
        assert s["bus"]["rejected"] == {}                   # nothing even reached the callbacks
        for p, d in s["safety"]["drops"].items():
            assert d.get("reordered", 0) < 5 and d.get("seq_jump", 0) == 0, (n, p, d)
    assert json.loads((out / "slave.stats.json").read_text())["diverged"] is None


@pytest.mark.timeout(120)
def test_without_security_the_attacker_gets_in_and_the_checks_count(tmp_path):
    """security: none, the same attacker: impersonation and the forged stop work (what the
    credentials are for), while the huge sequence number, the future stamp and the malformed
    control messages are dropped and counted, and nothing crashes."""
    codes, log, seen = launched_run(tmp_path, "att-none", extra=["transport.security=none"],
                                    attackers=[lambda ov: everything(ov)])
    out = tmp_path / "run"
    assert "security is none" in log                       # the warning at start
    assert seen[0]["peers_max"] >= 1 and seen[0]["state"] > 0
    st = read_stats(out)
    # the forged stop (kind diverged, naming the run id read off the start) ended the run with
    # the attacker's text
    assert seen[0]["run_id"] == st["slave"]["start"]["run_id"], (seen, st["slave"]["start"])
    assert any(s["stop"] and "ATTACKER" in (s["stop"]["reason"] or "") for s in st.values()), \
        ({n: s["stop"] for n, s in st.items()}, seen)
    # impersonation of m1 with sequence numbers just ahead: genuine messages were dropped
    assert st["slave"]["safety"]["drops"]["m1"].get("reordered", 0) > 20
    # what the checks can judge without credentials
    drops = {k: sum(s["safety"]["drops"][p].get(k, 0) for s in st.values() for p in s["safety"]["drops"])
             for k in ("seq_jump", "future_stamp")}
    assert drops["seq_jump"] >= 1 and drops["future_stamp"] >= 1, drops
    rej = {}
    for s in st.values():
        for k, v in s["bus"]["rejected"].items():
            rej[k] = rej.get(k, 0) + v
    assert rej.get("ctl_field", 0) >= 1 and rej.get("ctl_json", 0) + rej.get("ctl_size", 0) >= 1, rej
    assert rej.get("ctl_error", 0) == 0                    # no exception in a Zenoh callback
    assert "Traceback" not in log


@pytest.mark.timeout(120)
def test_mtls_a_node_cannot_speak_for_another(tmp_path):
    """security: mtls with one certificate per node. A process holding m1's certificate is
    admitted, yet cannot put on m2's keys (state, stop, liveliness); one with a certificate
    of another CA gets no link at all."""
    certs, evil = tmp_path / "certs", tmp_path / "evil"
    make_certs(certs)
    make_certs(evil)
    codes, log, seen = launched_run(
        tmp_path, "att-mtls", extra=["transport.security=mtls", f"transport.certs={certs}"], attackers=[
            lambda ov: {"connect": endpoints(ov, "tls"), "duration": 9.0, "victim": "m2",
                        "tls": {"dir": str(certs), "node": "m1"}},
            lambda ov: {"connect": endpoints(ov, "tls"), "duration": 9.0, "victim": "m2",
                        "tls": {"dir": str(evil), "node": "m2"}}])
    out = tmp_path / "run"
    assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
    assert seen[0]["peers_max"] >= 1 and seen[0]["state"] > 0      # admitted, it hears the run
    assert seen[1]["peers_max"] == 0                              # another CA: no link
    assert "ATTACKER" not in outputs_text(out)
    st = read_stats(out)
    for n, s in st.items():
        assert s["stop"] is None and s["ticks"] + s["ticks_skipped"] == s["ticks_planned"], (n, s["stop"])
        for p, d in s["safety"]["drops"].items():
            assert d.get("reordered", 0) < 5 and d.get("seq_jump", 0) == 0, (n, p, d)


@pytest.mark.timeout(90)
def test_a_fake_master_never_starts_the_run(tmp_path):
    """Master 2 is replaced by the attacker: token, ready with the right hash, state. One copy
    takes master 2's port before the run (the nodes connect to it), one connects to the two
    real nodes. Without the run's secret neither gets a link: the slave never starts (exit 3),
    and neither does master 1. (A hand-made Zenoh peer that accepts a login without checking
    it would get a link; its messages still lack the tags: tests/test_security_bus.py.)"""
    out = tmp_path / "run"
    ov = transport_overrides("att-fake", **{"transport.start_timeout": 5.0}) + RUN
    ep = endpoints(ov)
    specs = [spec_for(ov, listen=[ep[1]], duration=12.0, fake_peer="m2", run_attacks=False),
             spec_for(ov, connect=[ep[0], ep[2]], duration=12.0, fake_peer="m2", run_attacks=False)]
    with attackers_running(specs) as ps:
        time.sleep(1.5)                      # the port is taken before the nodes start
        with nodes(out, ov) as la:
            la.start("slave")
            la.start("m1")
            codes = la.wait(timeout=40)
            log = "\n".join(la.log)
        seen = [finish(p) for p in ps]
    assert all(s["peers_max"] == 0 for s in seen), seen
    assert codes == {"slave": 3, "m1": 3}, log
    assert "m2 never appeared" in log, log
    assert not (out / "slave.stats.json").exists()


@pytest.mark.timeout(60)
def test_a_lone_node_takes_no_forged_start_and_sigint_ends_its_wait(tmp_path):
    """security: none (the checks alone). Master 1 waits alone; the attacker sends starts with
    a string hash, one with t = 0 an hour ahead, a malformed one, and a well-formed one while
    master 1's peers are not alive. None is taken, and SIGINT ends the wait at once."""
    out = tmp_path / "run"
    ov = transport_overrides("att-lone", **{"transport.security": "none"}) + RUN
    cmd = [*cli_command(sys.executable), "node", "master1", str(SMOKE), "--out", str(out),
           *[a for o in ov for a in ("--set", o)]]
    node = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    a = attacker(spec_for(ov, connect=[endpoints(ov)[0]], duration=6.0, lone_start=True, period_s=0.05))
    try:
        seen = finish(a)
        node.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        text, _ = node.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        for p in (node, a):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.communicate()
    assert seen["peers_max"] >= 1 and seen["sent"] > 20
    assert node.returncode == 128 + signal.SIGINT, text
    assert took < 3.0, took
    assert "start agreed" not in text and "Traceback" not in text, text
