"""Bad files and arguments: every one ends with a clear message and exit status 2, no
traceback, and nothing left in the output folder that looks like a run."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import pytest
from click.testing import CliRunner

from dualtele.cli import cli
from mp_helpers import SMOKE, run_cli

COMMANDS = {   # command -> extra arguments besides CONFIG
    "validate": [],
    "run": ["--no-progress"],
    "launch": [],
    "node": None,              # `node master1 CONFIG --out DIR`
}


def invoke(cmd: str, config, out: Path | None, *extra: str):
    if cmd == "node":
        args = ["node", "master1", str(config)]
    else:
        args = [cmd, str(config), *COMMANDS[cmd]]
    if out is not None and cmd != "validate":
        args += ["--out", str(out)]
    return CliRunner().invoke(cli, [*args, *extra], catch_exceptions=True)


def assert_user_error(r, *needles: str) -> None:
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert isinstance(r.exception, SystemExit), r.exception        # not an escaped exception
    assert "Traceback" not in r.output
    for n in needles:
        assert n in r.output, (n, r.output)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / f"c{uuid.uuid4().hex[:6]}.yaml"
    p.write_text(text)
    return p


def no_run(out: Path) -> None:
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())


BAD = {
    "missing": (None, ["no such config file"]),
    "yaml": ("timing:\n  Ts: 0.01\n  duration: [1, 2\n", ["YAML syntax error at line 4, column 1"]),
    "type": ("timing:\n  Ts: fast\n", ["timing.Ts"]),
    "unknown": ("safety:\n  stale_gapp: 0.1\n", ["safety.stale_gapp", "unknown key"]),
    "range": ("safety:\n  stale_gap: -1\n", ["safety.stale_gap"]),
    "toplevel": ("- a\n- b\n", ["top level must be a mapping"]),
}


@pytest.mark.parametrize("cmd", list(COMMANDS))
@pytest.mark.parametrize("case", list(BAD))
def test_bad_config(tmp_path, cmd, case):
    text, needles = BAD[case]
    config = tmp_path / "nope.yaml" if text is None else write(tmp_path, text)
    out = tmp_path / "out"
    r = invoke(cmd, config, out)
    assert_user_error(r, str(config), *needles)
    no_run(out)


@pytest.mark.parametrize("cmd", ["run", "launch", "node"])
def test_unwritable_output_folder(tmp_path, cmd):
    target = Path("/sys") / f"dualtele-{uuid.uuid4().hex[:6]}"     # not writable even by root
    if os.access("/sys", os.W_OK) and os.geteuid() != 0:
        pytest.skip("/sys is writable here")
    r = invoke(cmd, SMOKE, target)
    assert_user_error(r, str(target), "cannot write there")
    # a path below a regular file
    f = tmp_path / "file"
    f.write_text("x")
    r = invoke(cmd, SMOKE, f)
    assert_user_error(r, str(f))
    assert "is a file" in r.output or "not a folder" in r.output     # click's check, or ours


@pytest.mark.parametrize("cmd", ["run", "launch", "node"])
def test_existing_run_refused_unless_overwrite(tmp_path, cmd):
    out = tmp_path / "out"
    out.mkdir()
    marker = "m1.csv" if cmd == "node" else "metrics.json"
    (out / marker).write_text("{}\n")
    before = sorted(p.name for p in out.iterdir())
    r = invoke(cmd, SMOKE, out)
    assert_user_error(r, str(out), "--overwrite")
    assert sorted(p.name for p in out.iterdir()) == before and (out / marker).read_text() == "{}\n"


def test_overwrite_replaces_a_run(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}\n")
    r = invoke("run", SMOKE, out, "--overwrite", "--set", "timing.duration=0.2", "--set", "output.figures=false")
    assert r.exit_code == 0, r.output
    assert (out / "metrics.json").read_text() != "{}\n"


def test_bad_override(tmp_path):
    r = invoke("validate", SMOKE, None, "--set", "safety.on_stale=maybe")
    assert_user_error(r, "safety.on_stale")
    r = invoke("validate", SMOKE, None, "--set", "noequals")
    assert_user_error(r, "expected dotted.key=value")


@pytest.mark.timeout(60)
def test_real_process_prints_no_traceback(tmp_path):
    """The same through a real interpreter: stderr has the message, no traceback."""
    cfg = write(tmp_path, "delays:\n  d1: [oops\n")
    for args in (["run", cfg, "--out", tmp_path / "o"], ["launch", cfg, "--out", tmp_path / "o"]):
        r = run_cli(args, timeout=30)
        assert r.returncode == 2, r.stdout
        assert "Traceback" not in r.stdout and "YAML syntax error at line" in r.stdout
    no_run(tmp_path / "o")
