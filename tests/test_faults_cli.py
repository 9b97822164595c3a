"""Bad files and arguments: every one ends with a clear message and exit status 2, no
traceback, and nothing left in the output folder that looks like a run."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import require
from dualtele.cli import cli
from dualtele.runtime.launcher import cli_command
from dualtele.transport.ports import free_base_port
from mp_helpers import SMOKE, reaped, run_cli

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
    # YAML itself keeps the later value silently: alpha would be 0.9
    "duplicate": ("alpha: 0.5\ntiming:\n  Ts: 0.01\nalpha: 0.9\n", ["duplicate key alpha (lines 1 and 4)"]),
    "duplicate_nested": ("timing:\n  Ts: 0.01\n  duration: 2\n  Ts: 0.02\n",
                         ["duplicate key timing.Ts (lines 2 and 4)"]),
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
    require(not (os.access("/sys", os.W_OK) and os.geteuid() != 0), "/sys is writable here", None)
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


def test_duplicate_keys_elsewhere(tmp_path):
    """A key given twice in a --set value, in a list's mapping, or in the config.yaml that
    `report` reads, is refused naming it; a merge key (`<<`) may still be overridden."""
    r = invoke("validate", SMOKE, None, "--set", "env={K_e: 1, K_e: 2}")
    assert_user_error(r, "env.K_e is given twice")
    cfg = write(tmp_path, "m1:\n operator:\n  force:\n   x:\n    kind: waypoints\n"
                          "    points: [{t: 0, v: 1, t: 2}]\n")
    assert_user_error(invoke("validate", cfg, None), "duplicate key m1.operator.force.x.points[0].t (lines 6 and 6)")
    merged = write(tmp_path, "timing: &t {Ts: 0.01, duration: 1}\nlimits:\n  warmup: 0.1\n"
                             "env:\n  <<: {K_e: 50, M_e: 5}\n  K_e: 80\n")
    r = invoke("validate", merged, None)
    assert r.exit_code == 0, r.output
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("name: x\nlimits: {warmup: 1}\nlimits: {warmup: 3}\n")
    r = CliRunner().invoke(cli, ["report", str(run)])
    assert_user_error(r, str(run / "config.yaml"), "duplicate key limits (lines 2 and 3)")


@pytest.mark.timeout(60)
def test_real_process_prints_no_traceback(tmp_path):
    """The same through a real interpreter: stderr has the message, no traceback."""
    cfg = write(tmp_path, "delays:\n  d1: [oops\n")
    for args in (["run", cfg, "--out", tmp_path / "o"], ["launch", cfg, "--out", tmp_path / "o"]):
        r = run_cli(args, timeout=30)
        assert r.returncode == 2, r.stdout
        assert "Traceback" not in r.stdout and "YAML syntax error at line" in r.stdout
    no_run(tmp_path / "o")


# ---------------------------------------------------------------- issue 12, section 5
ABSURD = {   # --set value -> what the message names
    "timing.duration=.inf": "timing.duration",
    "timing.duration=1e6": "timing.duration",
    "transport.start_timeout=.inf": "transport.start_timeout",
    "transport.listen.slave=[garbage]": "'garbage': not an endpoint",
    "transport.connect=[tcp/localhost:99999]": "port in 0..65535",
    "timing.Ts=1e-300": "timing.Ts",
    "slave.torque_limit=.inf": "slave.torque_limit",
    "m1.force_limit=.inf": "m1.force_limit",
    "safety.stale_gap=.inf": "safety.stale_gap",
    "safety.max_force=.nan": "safety.max_force",
    "m1.operator.force.x={kind: step, after: .nan}": "m1.operator.force.x",
    "m2.operator.rest.y={kind: sine, amplitude: .inf, freq: 1}": "m2.operator.rest.y",
    "m1.operator.rest.x={kind: waypoints, points: [[0, 0], [1, .inf]]}": "m1.operator.rest.x",
    "transport.zenoh_config=no-such-file.json5": "transport.zenoh_config",
}


@pytest.mark.parametrize("cmd", ["validate", "run", "node"])
@pytest.mark.parametrize("item", list(ABSURD))
def test_absurd_values_do_not_validate(tmp_path, cmd, item):
    out = tmp_path / "out"
    r = invoke(cmd, SMOKE, out, "--set", item)
    assert_user_error(r, ABSURD[item])
    no_run(out)       # e.g. no config.yaml left behind by a run that could not start


def test_too_many_ticks_names_the_limit(tmp_path):
    from dualtele.config import MAX_TICKS
    out = tmp_path / "out"
    r = invoke("run", SMOKE, out, "--set", "timing.Ts=0.001", "--set", "timing.duration=20000")
    assert_user_error(r, "timing", f"{MAX_TICKS:.0e}")
    no_run(out)


def test_deep_yaml_and_empty_file(tmp_path):
    deep = write(tmp_path, "".join(" " * i + "a:\n" for i in range(5000)))
    assert_user_error(invoke("validate", deep, None), "nested too deeply")
    flow = write(tmp_path, "name: " + "[" * 5000 + "]" * 5000 + "\n")
    assert_user_error(invoke("validate", flow, None), "nested")
    r = invoke("validate", SMOKE, None, "--set", "name=" + "[" * 5000 + "]" * 5000)
    assert_user_error(r, "nested")
    empty = write(tmp_path, "")
    assert_user_error(invoke("validate", empty, None), "is empty")
    assert_user_error(invoke("validate", write(tmp_path, "# only a comment\n"), None), "is empty")


def test_csv_profile_error_names_its_field(tmp_path):
    (tmp_path / "hand.csv").write_text("t,f\n0,1\n1,oops\n")
    for body, field in (("path: missing.csv\n    column: f", "m1.operator.force.x"),
                        ("path: hand.csv\n    column: f", "m1.operator.force.x"),
                        ("path: hand.csv\n    column: g", "m1.operator.force.x")):
        cfg = write(tmp_path, f"m1:\n operator:\n  force:\n   x:\n    kind: csv\n    {body}\n")
        r = invoke("validate", cfg, None)
        assert_user_error(r, field)
        assert "(top level)" not in r.output


@pytest.mark.parametrize("cmd", ["run", "launch", "node"])
def test_non_empty_folder_without_a_run_is_refused(tmp_path, cmd):
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("precious\n")
    r = invoke(cmd, SMOKE, out)
    assert_user_error(r, str(out), "holds no run", "--overwrite")
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_non_empty_folder_is_used_with_overwrite(tmp_path):
    out = tmp_path / "home"
    out.mkdir()
    (out / "notes.txt").write_text("keep\n")
    r = invoke("run", SMOKE, out, "--overwrite", "--set", "timing.duration=0.2", "--set", "output.figures=false")
    assert r.exit_code == 0, r.output
    assert (out / "notes.txt").read_text() == "keep\n" and (out / "metrics.json").is_file()


@contextlib.contextmanager
def read_only_folder(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() == 0:        # root writes through mode bits: a read-only mount instead
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True)
        require(r.returncode == 0, f"cannot mount a read-only tmpfs: {r.stderr.decode().strip()}", None)
        try:
            yield d
        finally:
            subprocess.run(["umount", str(d)], capture_output=True)
    else:
        d.chmod(0o555)
        try:
            yield d
        finally:
            d.chmod(0o755)


def test_node_out_on_a_read_only_folder(tmp_path):
    with read_only_folder(tmp_path) as d:
        r = invoke("node", SMOKE, d)
        assert_user_error(r, str(d), "cannot write there")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cmd", ["node", "launch"])
@pytest.mark.parametrize("inherited", ["default", "ignored"], ids=["sigint-default", "sigint-ignored"])
def test_ctrl_c_while_importing(tmp_path, cmd, inherited):
    """SIGINT 0.3 s after the start, while the interpreter still imports numpy, Pinocchio,
    Zenoh: one line and 130, never a traceback; also when SIGINT came in ignored (a launcher
    started from a background job), which used to leave the node waiting for its peers."""
    args = ["node", "master1"] if cmd == "node" else ["launch"]
    out = tmp_path / "out"
    cmdline = [*cli_command(sys.executable), *args, str(SMOKE), "--out", str(out),
               "--set", f"transport.base_port={free_base_port()}", "--set", "transport.start_timeout=30"]
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if inherited == "ignored" else None
    with reaped(subprocess.Popen(cmdline, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 start_new_session=True, preexec_fn=pre)) as p:
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        text, _ = p.communicate(timeout=20)
    assert p.returncode == 128 + signal.SIGINT, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
