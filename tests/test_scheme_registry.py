"""Schemes as plugins (dualtele/schemes/, docs/extending.md): found without a hand-kept list,
loaded from a file or a module outside the package or an installed entry point, refused
at load with one message when their declaration is wrong, and run by the law they declare."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, require
from dualtele.config import ConfigError, load_config
from dualtele.messages.codec import kind_of
from dualtele.schemes import registry

EXAMPLE = ROOT / "examples" / "pp"


def _example(tmp_path: Path, name: str, *edits: tuple[str, str], wire: int | None = None) -> Path:
    """examples/pp copied into tmp_path (outside the package) as scheme `name`, with edits to
    its source; -> the config's path."""
    src = (EXAMPLE / "pp.py").read_text().replace('name="pp"', f'name="{name}"')
    src = src.replace("cfg.schemes.pp.", f"cfg.schemes.{name}.").replace('"pp": PPCfg', f'"{name}": PPCfg')
    if wire is not None:
        src = src.replace(f'name="{name}",', f'name="{name}", wire={wire},')
    for old, new in edits:
        assert old in src, old
        src = src.replace(old, new)
    d = tmp_path / name
    d.mkdir()
    (d / f"{name}.py").write_text(src)
    cfg = yaml.safe_load((EXAMPLE / "pp.yaml").read_text())
    cfg["scheme"] = f"{name}.py"
    cfg["schemes"] = {name: cfg["schemes"]["pp"], "slave_pd": cfg["schemes"]["slave_pd"]}
    (d / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    return d / "cfg.yaml"


def test_the_shipped_schemes_are_the_package_modules():
    """Nothing lists them: each module of dualtele/schemes/ (not a `_` helper) is one, with two
    laws of its own and kinds no other scheme has."""
    shipped = registry.builtin_names()
    files = sorted(p.stem for p in (ROOT / "src/dualtele/schemes").glob("*.py")
                   if p.stem != "registry" and not p.stem.startswith("_"))
    assert list(shipped) == files and {"paper", "direct", "wave", "tdpa"} <= set(shipped)
    kinds = [kind_of(n, s) for s in shipped for n in ("m1", "slave")]
    assert len(set(kinds)) == len(kinds)
    assert [registry.get(s).name for s in shipped] == list(shipped)


def test_a_scheme_file_outside_the_package_runs_its_own_law(tmp_path):
    """The example, copied to a folder of its own, runs: master 1's command is the example's
    coupling -(K (x_m - x_s^d) + B (xd_m - xd_s^d)) of what it measured and received, to
    rounding (the guard engaged, the limit not binding), so its law ran and nothing else."""
    from dualtele.runtime.lockstep import run
    cfg = load_config(_example(tmp_path, "pptest"))
    assert cfg.scheme == str(tmp_path / "pptest" / "pptest.py") and registry.name_of(cfg.scheme) == "pptest"
    r = run(cfg, out_dir=tmp_path / "out")
    assert r.metrics["within_limits"]
    m = r.data["m1"]
    on = (m["engage"] == 1.0) & (m["saturated"] == 0.0) & (m["rx_slave_seq"] > 0)
    assert on.sum() > 300
    for a in ("x", "y"):
        want = -(200.0 * (m[f"x_meas_{a}"] - m[f"rx_slave_x_meas_{a}"])
                 + 5.0 * (m[f"xd_meas_{a}"] - m[f"rx_slave_xd_meas_{a}"]))
        assert np.max(np.abs(m[f"F_cmd_{a}"][on] - want[on])) < 1e-12
        assert np.max(np.abs(want[on])) > 1e-3                     # the coupling did work
    # the run folder's config names the file by its absolute path: it loads from anywhere
    again = load_config(tmp_path / "out" / "config.yaml")
    assert again.scheme == cfg.scheme and again.schemes.pptest.K == 200.0


def test_a_scheme_module_and_an_installed_entry_point(tmp_path):
    """A module on the path (`scheme: labschemes.pp2`) and an installed package's entry point
    in the group dualtele.schemes (`scheme: pp3`) load as a file does; `dualtele schema
    --markdown` lists an installed scheme's block."""
    pkg = tmp_path / "site" / "labschemes"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    for name, wire in (("pp2", 40), ("pp3", 41)):
        src = Path(_example(tmp_path, name, wire=wire)).parent / f"{name}.py"
        shutil.copy(src, pkg / f"{name}.py")
    dist = tmp_path / "site" / "labschemes-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: labschemes\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[dualtele.schemes]\npp3 = labschemes.pp3\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), os.environ.get("PYTHONPATH", "")])}
    cfg = tmp_path / "pp2" / "cfg.yaml"

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "dualtele", *args], env=env, capture_output=True, text=True,
                              timeout=120)
    p = cli("validate", str(cfg), "--set", "scheme=labschemes.pp2")
    assert p.returncode == 0 and "(pptest" not in p.stdout, p.stderr
    data = yaml.safe_load(cfg.read_text())
    data["schemes"] = {"pp3": data["schemes"]["pp2"]}
    (tmp_path / "pp3.yaml").write_text(yaml.safe_dump(data))
    p = cli("validate", str(tmp_path / "pp3.yaml"), "--set", "scheme=pp3")
    assert p.returncode == 0, p.stderr
    p = cli("schema", "--markdown")
    assert "`schemes.pp3.K`" in p.stdout, p.stderr


@pytest.mark.parametrize("edit, says", [
    ((' master=Law("pp_master", "master"', ' master=Law("pp_master", "slave"'), "declares no master law"),
    (("PP_PARAMS = MASTER_PARAMS.extend(", "PP_PARAMS = PD_SLAVE_PARAMS.extend("),
     "params block must extend the role's shared one"),
    (('(Entry("s_xd", "rx_slave_xd_meas"),)', '(Entry("s_xd", "rx_slave_xdd"),)'), "has no signal 'rx_slave_xdd'"),
    (("@kernel\ndef pp_master_tick", "def pp_master_tick"), "its tick is not a @kernel"),
    (("class PPCfg(Strict):", "import no_such_module\n\n\nclass PPCfg(Strict):"), "No module named 'no_such_module'"),
    (('name="{name}"', 'name="paper"'), "declared twice"),
])
def test_a_wrong_declaration_is_refused_at_load_with_one_message(tmp_path, edit, says):
    """No law runs as zeros: a missing or misplaced law, a block that does not extend the
    role's, an index entry naming no signal, a tick that is not compiled, a module that does
    not import, a name already taken: `dualtele run` ends with exit 2 and one message naming
    the scheme's file, before anything is compiled or written."""
    if "kernel" in says:
        from dualtele.jit import DISABLED
        require(not DISABLED, "compiled kernels (with NUMBA_DISABLE_JIT=1 a kernel is a plain function)", None)
    name = f"bad{abs(hash(says)) % 10000}"
    old, new = (e.replace("{name}", name) for e in edit)
    cfg = _example(tmp_path, name, (old, new))
    p = subprocess.run([sys.executable, "-m", "dualtele", "run", str(cfg), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert says in p.stderr and f"{name}.py" in p.stderr and "Traceback" not in p.stderr, p.stderr
    errors = [ln for ln in p.stderr.splitlines() if "Value error" in ln]
    assert len(errors) == 1, p.stderr
    assert not (tmp_path / "out").exists()


def test_two_schemes_with_one_wire_id_are_refused(tmp_path):
    """Kinds are stable ids, not list positions: a second scheme claiming another's is an
    error naming both (and a scheme without `wire` takes one derived from its name)."""
    load_config(_example(tmp_path, "wirea", wire=50))
    with pytest.raises(ConfigError, match=r"schemes 'wirea' .* and 'wireb' .* have the same wire id 50"):
        load_config(_example(tmp_path, "wireb", wire=50))
    ref = load_config(_example(tmp_path, "wirec")).scheme
    w = registry.get(ref).wire_id
    assert 8 <= w <= registry.MAX_WIRE and kind_of("m1", ref) == 1 + 2 * w


def test_an_unknown_scheme_or_block_is_one_message(tmp_path):
    smoke = ROOT / "configs" / "smoke.yaml"
    with pytest.raises(ConfigError, match="unknown scheme 'nosuch': one of direct, paper, tdpa, wave") as e:
        load_config(smoke, ["scheme=nosuch"])
    assert str(e.value).count("\n") == 1
    with pytest.raises(ConfigError, match="no scheme declares the block 'foo'"):
        load_config(smoke, ["schemes.foo.b=1"])
    with pytest.raises(ConfigError, match=r"schemes.wave.b: Input should be greater than 0"):
        load_config(smoke, ["schemes.wave.b=-1"])


def test_the_extending_guide_names_what_a_scheme_imports():
    """docs/extending.md's example is the example's own file, and every name the guide tells a
    scheme author to import is in dualtele.plugin."""
    import dualtele.plugin as plugin
    doc = (ROOT / "docs" / "extending.md").read_text()
    assert "examples/pp/pp.py" in doc and "NUMBA_DISABLE_JIT=1" in doc
    for name in plugin.__all__:
        assert hasattr(plugin, name), name
    body = textwrap.dedent((EXAMPLE / "pp.py").read_text())
    assert len(body.splitlines()) <= 80
