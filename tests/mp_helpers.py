"""Helpers of the multi-process tests: free ports, unique session ids, bounded runs that
always clean up, network namespaces."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from contextlib import contextmanager
from pathlib import Path

from conftest import AS_ROOT, require
from dualtele.runtime.launcher import Launcher, cli_command
from dualtele.transport.ports import free_base_port

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"




def session_id(tag: str) -> str:
    return f"t-{tag}-{uuid.uuid4().hex[:8]}"


def transport_overrides(tag: str, **extra) -> list[str]:
    o = [f"transport.session_id={session_id(tag)}", f"transport.base_port={free_base_port()}"]
    o += [f"{k}={v}" for k, v in extra.items()]
    return o


def read_stats(out: Path) -> dict:
    return {n: json.loads((out / f"{n}.stats.json").read_text()) for n in ("m1", "m2", "slave")}


@contextmanager
def nodes(out: Path, overrides, config: Path = SMOKE, wrap=None, echo=None):
    """A Launcher whose processes are all stopped and reaped when the block ends (also on
    failure or timeout)."""
    lines: list[str] = []

    def keep(s: str) -> None:
        lines.append(s)
        if echo:
            echo(s)
    la = Launcher(config, out, overrides, echo=keep, wrap=wrap)
    la.log = lines
    try:
        yield la
    finally:
        if la.running():
            la.stop(grace_s=5.0)
        la.kill()
        if la.running():   # pragma: no cover - cannot happen after SIGKILL + wait
            raise RuntimeError("processes survived SIGKILL")


def undisturbed_run(tmp_path: Path, tag: str, overrides, config: Path) -> Path:
    """Run the three nodes to their end and return the run folder, once more if the first run
    had a safe episode. A host stall longer than safety.stale_gap (0.2 s) sends the nodes safe
    for a moment: a real and correct reaction, but then the run differs from the lock-step run
    by design and says nothing about agreement. A second disturbed run fails the test."""
    for attempt in (1, 2):
        out = tmp_path / f"run{attempt}"
        with nodes(out, transport_overrides(f"{tag}{attempt}") + list(overrides), config=config) as la:
            la.start_all()
            codes = la.wait(timeout=80)
            log = "\n".join(la.log)
        assert codes == {"slave": 0, "m1": 0, "m2": 0}, log
        # a stall over timing.resync_after skips ticks: the run differs from lock-step as well
        episodes = {n: s["safety"]["episodes"] + s["ticks_skipped"] for n, s in read_stats(out).items()}
        if not any(episodes.values()):
            return out
        print(f"attempt {attempt}: safe episodes or skipped ticks {episodes} (host stalls); repeating")
    raise AssertionError(f"safe episodes in both attempts: {episodes}")


@contextmanager
def reaped(p: subprocess.Popen):
    """`with reaped(Popen(..., start_new_session=True)) as p:` kills p's whole process group
    on the way out if p is still running (a failed wait or assertion, a timeout)."""
    try:
        yield p
    finally:
        if p.poll() is None:
            os.killpg(p.pid, 9)
            p.communicate()


def run_cli(args, timeout: float, env=None) -> subprocess.CompletedProcess:
    """`dualtele ARGS` in its own process group; the whole group is killed on timeout."""
    p = subprocess.Popen([*cli_command(sys.executable), *map(str, args)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True,
                         env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, 9)
        out, _ = p.communicate()
        raise AssertionError(f"dualtele {' '.join(map(str, args))} did not finish in {timeout} s:\n{out}")
    finally:
        try:
            os.killpg(p.pid, 9)     # anything the command left behind in its group
        except ProcessLookupError:
            pass
    return subprocess.CompletedProcess(p.args, p.returncode, out, "")


# ------------------------------------------------------------------ network namespaces
def require_netns(bridge: bool = False) -> None:
    """Skip (by hand) or fail (CI: .ci/run provides root and iproute2) unless network
    namespaces with veth links (and, with `bridge`, a bridge) can be made here; a kernel or
    container that refuses them is a skip with its reason either way."""
    require(os.geteuid() == 0, "network namespaces need root", AS_ROOT)
    require(shutil.which("ip") is not None, "iproute2's `ip` is not installed", "apt-get install iproute2")
    name = f"dtprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    require(r.returncode == 0, f"ip netns add failed: {r.stderr.strip()}", None)
    try:
        r = subprocess.run(["ip", "-n", name, "link", "add", "pa", "type", "veth", "peer", "name", "pb"],
                           capture_output=True, text=True)
        require(r.returncode == 0, f"no veth support: {r.stderr.strip()}", None)
        if bridge:
            r = subprocess.run(["ip", "-n", name, "link", "add", "br0", "type", "bridge"], capture_output=True, text=True)
            require(r.returncode == 0, f"no bridge support: {r.stderr.strip()}", None)
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


@contextmanager
def three_namespaces(tag: str):
    """Three namespaces joined through a bridge in a fourth by veth links; yields
    {node: (namespace, address)}; everything is deleted afterwards."""
    sfx = f"{os.getpid() % 100000}{tag}"
    hub = f"dth{sfx}"
    names = {n: f"dt{n[:2]}{sfx}" for n in ("m1", "m2", "slave")}
    net = 10 + os.getpid() % 200
    addrs = {"m1": f"10.{net}.7.1", "m2": f"10.{net}.7.2", "slave": f"10.{net}.7.3"}
    made: list[str] = []

    def ip(*a):
        subprocess.run(["ip", *a], check=True, capture_output=True, text=True)
    try:
        ip("netns", "add", hub)
        made.append(hub)
        ip("-n", hub, "link", "add", "br0", "type", "bridge")
        ip("-n", hub, "link", "set", "br0", "up")
        for i, (n, ns) in enumerate(names.items()):
            ip("netns", "add", ns)
            made.append(ns)
            ip("link", "add", f"v{i}{sfx}"[:15], "netns", ns, "type", "veth", "peer", "name", f"h{i}", "netns", hub)
            ip("-n", hub, "link", "set", f"h{i}", "master", "br0")
            ip("-n", hub, "link", "set", f"h{i}", "up")
            ip("-n", ns, "addr", "add", f"{addrs[n]}/24", "dev", f"v{i}{sfx}"[:15])
            ip("-n", ns, "link", "set", f"v{i}{sfx}"[:15], "up")
            ip("-n", ns, "link", "set", "lo", "up")
        yield {n: (names[n], addrs[n]) for n in names}
    finally:
        for ns in reversed(made):
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), 9)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
