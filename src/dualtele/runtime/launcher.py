"""Start the three node processes, stream their logs with a prefix, wait, report each exit.

Each node is a fresh interpreter (`dualtele node ...`) in its own process
group, so nothing is forked with an open Zenoh session and a stop reaches a node's whole
group. `stop()` sends SIGINT (the nodes ramp out, end their loop and write their outputs),
then SIGKILL to whatever is still running after the grace period. The nodes know the
launcher's pid and stop by themselves the moment it dies (runtime/parentwatch.py); their
logs are read to the end even when the launcher's own output is gone, and each node also
writes its log into the run folder (`<node>.log`).

Credentials per run (docs/security.md): unless the config names its own, the launcher makes a
fresh secret (`security: password`) or a fresh CA and node certificates (`security: mtls`) in
memory and hands each node what it needs (the secret; its own certificate and key and the
CA's certificate) through a pipe the node inherits (DUALTELE_CREDENTIALS_FD) and reads once at
its start. Nothing of it is ever on disk, so nothing outlives the run whoever dies first (a
SIGKILL of the launcher included), and the run's recorded `config.yaml` names no credential: a
recorded config launched again gets fresh ones. On one machine nothing needs setting up, and
no process without the run's credentials can join the run.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

from dualtele.config import ConfigError, load_config
from dualtele.early import HELD
from dualtele.runtime.exits import (EXIT_LAUNCHER_LOST, EXIT_MISMATCH, EXIT_PEER_LOST, EXIT_PEER_TIMEOUT,
                                    EXIT_STOPPED, EXIT_WRITE_FAILED)
from dualtele.runtime.parentwatch import ENV as PARENT_ENV
from dualtele.transport.certs import cert_pems
from dualtele.transport.credentials import CRED_FD_ENV, launch_payload


def cli_command(python: str = sys.executable) -> list[str]:
    """The `dualtele` command in a fresh interpreter (`-m dualtele.cli` would import the CLI
    module twice: once as __main__, once by the subsystems that register commands), through
    the entry point that installs the signal handlers before any heavy import."""
    return [python, "-c", "from dualtele.entry import main; main()"]


def _echo(line: str) -> None:
    sys.stdout.write(line + "\n")     # one write per line: the three pumps' lines never interleave
    sys.stdout.flush()


CLI_OF = {"m1": "master1", "m2": "master2", "slave": "slave"}
START_ORDER = ("slave", "m1", "m2")


class Launcher:
    def __init__(self, config: Path, out: Path, overrides: Sequence[str] = (), *,
                 echo: Callable[[str], None] | None = None, python: str = sys.executable,
                 wrap: dict[str, list[str]] | None = None, extra_args: Sequence[str] = (),
                 env: dict[str, str] | None = None):
        self.config, self.out = Path(config), Path(out)
        self.overrides = list(overrides)
        self.echo = echo or _echo
        self.python = python
        self.wrap = wrap or {}            # node -> command prefix (e.g. ["ip", "netns", "exec", "ns1"])
        self.extra_args = list(extra_args)
        # the nodes watch this process and stop (ramped out, outputs written) the moment it dies
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid()), **(env or {})}
        self.cred_mode: str | None = None     # this run's credentials, in memory (made at the first start)
        self._secret: bytes | None = None
        self._pems: dict | None = None
        self._creds_done = False
        self.procs: dict[str, subprocess.Popen] = {}
        self.lines: dict[str, list[str]] = {}
        self._threads: list[threading.Thread] = []

    def command(self, node: str) -> list[str]:
        cmd = [*cli_command(self.python), "node", CLI_OF[node], str(self.config), "--out", str(self.out)]
        for o in self.overrides:
            cmd += ["--set", o]
        return self.wrap.get(node, []) + cmd + self.extra_args

    def make_credentials(self) -> None:
        """A secret or certificates for this run, unless the config names its own."""
        if self._creds_done:
            return
        self._creds_done = True

        try:
            tr = load_config(self.config, self.overrides).transport
        except ConfigError:
            return                  # the nodes say what is wrong with the config
        if tr.security == "password" and tr.keys is None:
            self.cred_mode, self._secret = "password", secrets.token_bytes(32)
        elif tr.security == "mtls" and tr.certs is None:
            self.cred_mode, self._pems = "mtls", cert_pems()

    def _credentials_pipe(self, node: str) -> int | None:
        """The read end of a pipe that holds `node`'s credentials (the write end is closed:
        the node reads to the end), or None if the config names its own."""
        if self.cred_mode is None:
            return None
        data = launch_payload(self.cred_mode, node, self._secret, self._pems)
        r, w = os.pipe()                  # ~100 bytes (a secret) to ~2 KiB (certificates): within a pipe's buffer
        try:
            os.write(w, data)
        finally:
            os.close(w)
        return r

    def start(self, node: str, overrides: Sequence[str] = ()) -> subprocess.Popen:
        self.make_credentials()
        cmd = self.command(node) + [a for o in overrides for a in ("--set", o)]
        # the child starts with SIGINT/SIGTERM blocked (a mask survives exec): a stop sent while
        # its interpreter still starts stays pending until dualtele.entry has its handlers in
        # place and unblocks them, instead of a KeyboardInterrupt traceback from the start-up
        rfd = self._credentials_pipe(node)
        env = self.env if rfd is None else {**self.env, CRED_FD_ENV: str(rfd)}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, HELD)
        try:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 text=True, bufsize=1, start_new_session=True, env=env,
                                 pass_fds=() if rfd is None else (rfd,))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            if rfd is not None:
                os.close(rfd)
        self.procs[node] = p
        self.lines[node] = []
        t = threading.Thread(target=self._pump, args=(node, p), daemon=True)
        t.start()
        self._threads.append(t)
        return p

    def start_all(self, order: Sequence[str] = START_ORDER, gap_s: float = 0.0) -> None:
        for i, n in enumerate(order):
            if i and gap_s:
                time.sleep(gap_s)
            self.start(n)

    def _pump(self, node: str, p: subprocess.Popen) -> None:
        """Read a node's log to its end, whatever happens to our own output: a node whose pipe
        nobody reads would block on its next line once the pipe is full."""
        tag = f"[{CLI_OF[node]:>7}]"
        echo = True
        try:
            for line in p.stdout:
                line = line.rstrip("\n")
                self.lines[node].append(line)
                if echo:
                    try:
                        self.echo(f"{tag} {line}")
                    except (OSError, ValueError):       # our stdout is gone: keep reading, stop echoing
                        echo = False
        except (OSError, ValueError):                   # the pipe was closed on our side
            pass

    def running(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None]

    def wait(self, timeout: float | None = None, should_stop: Callable[[], bool] | None = None) -> dict[str, int | None]:
        """Wait for every node (or the timeout, or should_stop()); return the exit codes so far."""
        end = None if timeout is None else time.monotonic() + timeout
        while self.running():
            if end is not None and time.monotonic() > end:
                break
            if should_stop is not None and should_stop():
                break
            time.sleep(0.05)
        return self.codes()

    def codes(self) -> dict[str, int | None]:
        return {n: p.poll() for n, p in self.procs.items()}

    def signal_all(self, sig: int) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass

    def stop(self, grace_s: float = 10.0) -> dict[str, int | None]:
        """SIGINT to every running node, SIGKILL after the grace period; reap everything."""
        self.signal_all(signal.SIGINT)
        end = time.monotonic() + grace_s
        while self.running() and time.monotonic() < end:
            time.sleep(0.05)
        self.kill()
        return self.codes()

    def kill(self) -> None:
        self.signal_all(signal.SIGKILL)
        for p in self.procs.values():
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
        for t in self._threads:
            t.join(timeout=2)

    def __enter__(self) -> "Launcher":
        return self

    def __exit__(self, *exc) -> None:
        if self.running():
            self.stop(grace_s=5.0)
        else:
            self.kill()     # reaps, joins the log threads


def describe_exit(code: int | None) -> str:
    if code is None:
        return "still running (killed)"
    if code == 0:
        return "ok"
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    known = {2: "configuration or output error", EXIT_PEER_TIMEOUT: "peer wait timed out",
             EXIT_STOPPED: "stopped early at a peer's request", EXIT_MISMATCH: "peer runs another experiment",
             EXIT_PEER_LOST: "lost a peer (went safe, outputs written)",
             EXIT_WRITE_FAILED: "could not write its time series (disk full?); stopped, complete rows kept",
             EXIT_LAUNCHER_LOST: "its launcher died; stopped, outputs written"}
    if code in known:
        return f"exit {code}: {known[code]}"
    if code > 128:
        try:
            return f"exit {code}: stopped by {signal.Signals(code - 128).name}"
        except ValueError:
            pass
    return f"exit {code}"
