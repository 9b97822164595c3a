"""`conftest.require`, the one way a test depends on its environment: a prerequisite that
.ci/run provides (a Debian package, root) fails the test under CI=true and skips it by hand;
one that no install can provide skips it either way, with its reason. Checked on a tiny
generated test file in a pytest run of its own."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TINY = f"""
import sys
sys.path.insert(0, {str(TESTS)!r})
from conftest import require

def test_package():
    require(False, "the frobnicator driver is missing", "apt-get install frobnicator")

def test_kernel():
    require(False, "this kernel has no sch_netem", None)

def test_met():
    require(True, "never said", "never said")
"""


def _outcomes(tmp_path: Path, ci: str | None) -> dict[str, tuple[str, str]]:
    """test name -> (passed | skipped | failed, message) of a pytest run of TINY."""
    (tmp_path / "test_tiny.py").write_text(TINY)
    junit = tmp_path / f"junit-{ci}.xml"
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}",
                        "--rootdir", str(tmp_path), str(tmp_path / "test_tiny.py")],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 1), p.stdout + p.stderr
    out = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        kids = [c for c in case if c.tag in ("skipped", "failure", "error")]
        kind = {"skipped": "skipped", "failure": "failed", "error": "error"}[kids[0].tag] if kids else "passed"
        out[case.get("name")] = (kind, kids[0].get("message", "") if kids else "")
    return out


@pytest.mark.timeout(150)
@pytest.mark.parametrize("ci", [None, "", "false"])
def test_by_hand_a_missing_prerequisite_skips_saying_how_to_install(tmp_path, ci):
    r = _outcomes(tmp_path, ci)
    assert r["test_package"][0] == "skipped"
    assert "the frobnicator driver is missing" in r["test_package"][1]
    assert "apt-get install frobnicator" in r["test_package"][1]
    assert r["test_kernel"][0] == "skipped" and "this kernel has no sch_netem" in r["test_kernel"][1], r
    assert r["test_met"][0] == "passed"


@pytest.mark.timeout(150)
@pytest.mark.parametrize("ci", ["true", "1"])
def test_in_ci_a_prerequisite_ci_provides_fails_saying_what_to_install(tmp_path, ci):
    r = _outcomes(tmp_path, ci)
    kind, msg = r["test_package"]
    assert kind == "failed", r
    assert "the frobnicator driver is missing" in msg and "apt-get install frobnicator" in msg
    kind, msg = r["test_kernel"]                 # nothing can install a kernel's qdisc: still a skip
    assert kind == "skipped" and "this kernel has no sch_netem" in msg, r
    assert r["test_met"][0] == "passed"


def test_every_environment_skip_goes_through_require():
    """No test skips on its own (a quiet skip is how a broken feature hid in CI): each uses
    conftest.require(condition, what, how_to_install), with None where no install can help."""
    offenders = []
    for f in sorted(TESTS.glob("*.py")):
        if f.name == "conftest.py":
            continue
        for i, line in enumerate(f.read_text().splitlines(), 1):
            if re.search(r"pytest\.(skip|importorskip)\(|mark\.skipif|mark\.skip\b", line):
                offenders.append(f"{f.name}:{i}: {line.strip()}")
    assert not offenders, "use conftest.require instead of a skip:\n" + "\n".join(offenders)
