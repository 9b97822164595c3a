"""The key file and the listen ports, checked before a node writes anything (issue 18, items
8-10): every key-file problem (mode 0640, missing, a folder, not JSON, an empty
`transport.keys`, a symbolic link, another user's file) and a port already in use end with
one message and exit 2, from `validate`, `node` and `launch` alike, before `config.yaml` or a
CSV exists; no Python or Rust traceback."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest
from click.testing import CliRunner

from dualtele.cli import cli
from dualtele.config import ConfigError, load_config
from dualtele.runtime.loop import make_inbox
from dualtele.transport.credentials import Credentials
from dualtele.transport.ports import free_base_port
from dualtele.transport.security import read_key_file, write_key_file
from dualtele.transport.zenoh_bus import ZenohBus
from mp_helpers import SMOKE, run_cli


def other_users_file(tmp_path: Path) -> Path:
    """A key file that belongs to another user: chown'ed as root, else a system file."""
    if os.geteuid() == 0:
        p = tmp_path / "theirs.json"
        write_key_file(p)
        os.chown(p, 65534, 65534)
        return p
    return next(p for p in (Path("/etc/hostname"), Path("/etc/passwd")) if p.exists())


def problems(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """case -> (transport.keys value, words of the one message)."""
    good = tmp_path / "good.json"
    write_key_file(good)
    loose = tmp_path / "loose.json"
    write_key_file(loose)
    os.chmod(loose, 0o640)
    (tmp_path / "folder").mkdir()
    (tmp_path / "text.json").write_text("not json at all\n")
    os.chmod(tmp_path / "text.json", 0o600)
    (tmp_path / "link.json").symlink_to(good)
    return {"mode 0640": (str(loose), "readable by other users"),
            "missing": (str(tmp_path / "none.json"), "no such key file"),
            "a folder": (str(tmp_path / "folder"), "is a folder"),
            "not JSON": (str(tmp_path / "text.json"), "not a dualtele key file"),
            "empty": ('""', "transport.keys: empty"),      # (`transport.keys=` alone is null: the default)
            "a symbolic link": (str(tmp_path / "link.json"), "symbolic link"),
            "another user's": (str(other_users_file(tmp_path)), "owned by")}


def test_each_key_file_problem_is_one_message(tmp_path):
    for case, (value, words) in problems(tmp_path).items():
        if not value.startswith('"'):
            with pytest.raises(ConfigError, match=words):
                read_key_file(Path(value))
    p = tmp_path / "good.json"
    assert len(read_key_file(p)) == 32 and stat.S_IMODE(p.stat().st_mode) == 0o600


@pytest.mark.parametrize("command", ["validate", "node", "launch"])
def test_key_file_problems_end_before_anything_is_written(tmp_path, command, monkeypatch):
    """In-process (click's runner) for every case; each gives exit 2 and its one message, and
    the run folder holds nothing: no config.yaml, no header-only CSV."""
    def no_exit(code):                  # a node that got past its checks must not end pytest
        raise SystemExit(code)
    monkeypatch.setattr(os, "_exit", no_exit)
    for case, (value, words) in problems(tmp_path).items():
        out = tmp_path / f"out-{command}-{case.replace(' ', '_')}"
        args = {"validate": ["validate", str(SMOKE)], "node": ["node", "master1", str(SMOKE), "--out", str(out)],
                "launch": ["launch", str(SMOKE), "--out", str(out)]}[command]
        r = CliRunner().invoke(cli, [*args, "--set", f"transport.keys={value}", "--set", "transport.start_timeout=1",
                                     "--set", f"transport.base_port={free_base_port()}"], catch_exceptions=True)
        assert r.exit_code == 2, (case, r.exit_code, r.output, r.exception)
        assert isinstance(r.exception, SystemExit), (case, r.exception)
        assert words in r.output and "Traceback" not in r.output, (case, r.output)
        assert r.output.count("Error") == 1, (case, r.output)
        assert not out.exists() or not any(out.iterdir()), (case, list(out.iterdir()))


def test_a_node_process_with_a_loose_key_file(tmp_path):
    """The real process: one line, exit 2, nothing in the run folder."""
    k = tmp_path / "k.json"
    write_key_file(k)
    os.chmod(k, 0o640)
    out = tmp_path / "run"
    r = run_cli(["node", "master1", SMOKE, "--out", out, "--set", f"transport.keys={k}"], 60)
    assert r.returncode == 2, r.stdout
    assert r.stdout.strip().count("\n") == 0 and "readable by other users" in r.stdout, r.stdout
    assert not out.exists() or not any(out.iterdir())


@pytest.fixture
def taken_port():
    """A base port whose second port (master 2's) a listener already holds."""
    base = free_base_port()
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", base + 1))
    s.listen()
    try:
        yield base
    finally:
        s.close()


def test_launch_on_ports_in_use_is_one_message(tmp_path, taken_port):
    """A second launch on ports in use: exit 2, one message naming the port and what to set,
    before any node starts or anything is written (was: three tracebacks with Rust paths)."""
    out = tmp_path / "run"
    for args in (["launch", SMOKE, "--out", out], ["node", "master2", SMOKE, "--out", out]):
        r = run_cli([*args, "--set", f"transport.base_port={taken_port}"], 60)
        assert r.returncode == 2, r.stdout
        assert f"port {taken_port + 1} is already in use" in r.stdout, r.stdout
        assert "--set transport.base_port=" in r.stdout, r.stdout
        assert "Traceback" not in r.stdout and ".rs:" not in r.stdout, r.stdout
        assert r.stdout.strip().count("\n") == 0, r.stdout
        assert not out.exists() or not any(out.iterdir())
    r = run_cli(["node", "master1", SMOKE, "--out", out, "--set", f"transport.base_port={taken_port}",
                 "--set", "transport.start_timeout=0.5"], 60)
    assert r.returncode == 3, r.stdout          # master 1's own port is free: it starts and waits


def test_a_port_taken_after_the_check_is_one_message_too(taken_port):
    """Between the check and Zenoh's listen another process may take the port: the session's
    error becomes the same message (no Rust source paths)."""
    cfg = load_config(SMOKE, [f"transport.base_port={taken_port}", "transport.security=none"])
    bus = ZenohBus(cfg, "m2", make_inbox(cfg, "m2"), log=lambda s: None, creds=Credentials("none"))
    with pytest.raises(ConfigError) as e:
        bus.open()
    bus.close()
    msg = str(e.value)
    assert f"port {taken_port + 1} is already in use" in msg and "transport.base_port" in msg, msg
    assert ".rs:" not in msg


def test_validate_checks_a_certificate_folder_as_a_machine_holds_it(tmp_path):
    """mtls: a machine holds ca.pem and its own node's pair only; `validate` checks what is
    there, `launch` (three local nodes) needs all three pairs."""
    from dualtele.transport.certs import make_certs
    from dualtele.transport.credentials import check_credentials
    make_certs(tmp_path / "c")
    for n in ("m1", "slave"):
        for x in ("pem", "key"):
            (tmp_path / "c" / f"{n}.{x}").unlink()
    cfg = load_config(SMOKE, ["transport.security=mtls", f"transport.certs={tmp_path / 'c'}"])
    assert "certificates in" in check_credentials(cfg)
    with pytest.raises(ConfigError, match="m1.pem: missing"):
        check_credentials(cfg, all_nodes=True)
    os.chmod(tmp_path / "c" / "m2.key", 0o644)
    with pytest.raises(ConfigError, match="readable by other users"):
        check_credentials(cfg)
