"""Every shipped config validates and runs; the paper's three experiments run their full
duration, stable, with their objective errors bounded; runs are deterministic."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIGS
from dualtele.config import load_config
from dualtele.runtime.lockstep import run

ALL_CONFIGS = sorted(p for p in CONFIGS.rglob("*.yaml"))


def dualtele(*args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "dualtele.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


@pytest.mark.parametrize("path", ALL_CONFIGS, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_every_config_validates_and_runs_briefly(path):
    cfg = load_config(path, ["timing.duration=0.3"])
    r = run(cfg)
    assert r.metrics["within_limits"], r.metrics["diverged"]
    assert len(r.data["slave"]["t"]) == cfg.timing.n_ticks // cfg.output.decimate + 1


# Bounds: the measured figures of this version (in the comment) with head-room for seeds and
# platforms; a regression in the controllers or the observer moves them by far more.
#          x_s nrmse, F_e nrmse, F_h nrmse (both masters), observer rms [N]
PAPER = {
    "exp1":      (0.20, 0.40, 0.05, 0.05),   # measured 0.118, 0.255, 0.011, 0.010
    "exp2_soft": (0.10, 0.40, 0.05, 0.05),   # measured 0.021, 0.240, 0.023, 0.006
    "exp3_hard": (0.25, 0.45, 0.05, 0.05),   # measured 0.149, 0.289, 0.008, 0.007
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(PAPER))
def test_paper_experiment_full_duration(name, tmp_path):
    out = tmp_path / name
    p = dualtele("run", CONFIGS / "paper" / f"{name}.yaml", "--out", out, "--no-progress")
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["within_limits"] is True
    assert m["duration_s"] == pytest.approx(25.0)
    xs, fe, fh, obs = PAPER[name]
    assert m["objectives"]["x_s"]["nrmse"] < xs
    assert m["objectives"]["F_e"]["nrmse"] < fe
    assert m["objectives"]["F_h1"]["nrmse"] < fh and m["objectives"]["F_h2"]["nrmse"] < fh
    assert m["observer"]["m1"]["rms"] < obs and m["observer"]["m2"]["rms"] < obs
    assert m["sliding"]["max_abs_S"] < 20.0          # inside phi's boundary layer
    for f in ("m1.csv", "m2.csv", "slave.csv", "columns.json", "config.yaml", "figures/teleoperation.png"):
        assert (out / f).stat().st_size > 0
    # the recorded effective config reproduces the run's hash
    assert load_config(out / "config.yaml").hash() == m["config_hash"]


def test_same_seed_same_bits_other_seed_other_noise(tmp_path):
    cfgs = [load_config(CONFIGS / "paper" / "exp2_soft.yaml", ["timing.duration=2", f"timing.seed={s}"]) for s in (5, 5, 6)]
    outs = []
    for i, c in enumerate(cfgs):
        run(c, out_dir=tmp_path / str(i))
        outs.append({n: (tmp_path / str(i) / f"{n}.csv").read_bytes() for n in ("m1", "m2", "slave")})
    assert outs[0] == outs[1]
    assert outs[0]["m1"] != outs[2]["m1"]


def test_effective_config_and_overrides_are_recorded(tmp_path):
    out = tmp_path / "r"
    p = dualtele("run", CONFIGS / "paper" / "exp2_soft.yaml", "--set", "timing.duration=0.5",
                 "--set", "alpha=0.8", "--out", out)
    assert p.returncode == 0, p.stderr
    cfg = load_config(out / "config.yaml")
    assert cfg.alpha == 0.8 and cfg.timing.duration == 0.5
    assert len(np.loadtxt(out / "slave.csv", delimiter=",", skiprows=1)) == 51


BAD = [
    ("m1.impedance.M=0", "m1.impedance.M"),
    ("alpha=1.5", "alpha"),
    ("delays.d2=-0.1", "delays.d2"),
    ("timing.Ts=0", "timing.Ts"),
    ("slave.phi=0", "slave.phi"),
    ("slave.K_slid=-1", "slave.K_slid"),
    ("slave.arm.link_masses=[1.0, 0.0]", "slave.arm.link_masses"),
    ("slave.arm.home=[0.3, 0.01]", "singularity"),
    ("m1.operator.rest.x={kind: constant, value: 0.6}", "workspace"),
    ("env.K_e=stiff", "env.K_e"),
    ("slave.colour=red", "unknown key"),
    ("timing.Ts", "expected dotted.key=value"),
]


@pytest.mark.parametrize("override,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_values_exit_2_naming_the_field(override, needle):
    path = CONFIGS / "paper" / "exp1.yaml"
    p = dualtele("validate", path, "--set", override)
    assert p.returncode == 2
    assert needle in p.stderr
    assert "Traceback" not in p.stderr
    if override != "timing.Ts":
        assert str(path) in p.stderr          # the message names the file


def test_validate_accepts_every_shipped_config():
    for path in ALL_CONFIGS:
        p = dualtele("validate", path)
        assert p.returncode == 0, (path, p.stderr)


def test_docs_config_reference_lists_every_field():
    """docs/config.md is generated from the schema (`dualtele schema --markdown`): keep it current."""
    from conftest import ROOT
    from dualtele.config import schema_markdown
    doc = (ROOT / "docs" / "config.md").read_text()
    missing = [line.split("|")[1].strip() for line in schema_markdown().splitlines()
               if line.startswith("| `") and line.split("|")[1].strip() not in doc]
    assert not missing, f"regenerate docs/config.md; missing {missing[:5]}"


def test_docs_outputs_tables_are_the_declaration():
    """docs/outputs.md's column tables are generated from topology.py (`dualtele schema
    --outputs`), and every column a run records is named in them."""
    from conftest import ROOT
    from dualtele.topology import NODES, layout, outputs_markdown
    doc = (ROOT / "docs" / "outputs.md").read_text()
    assert outputs_markdown().strip() in doc, "regenerate docs/outputs.md with `dualtele schema --outputs`"
    for n in NODES:
        for name in layout(n).index:
            generic = name.replace("rx_m1_", "rx_<other>_").replace("rx_m2_", "rx_<other>_")
            assert any(f"`{c}`" in doc for c in (name, f"{name}_x", f"{name}_1", generic)), (n, name)


@pytest.mark.timeout(120)
def test_ctrl_c_keeps_every_whole_tick_and_no_metrics(tmp_path):
    """SIGINT to `dualtele run`: exit 130 with a message, the CSVs hold the same whole ticks
    (no half-filled row), and no metrics.json marks the run as complete."""
    import signal
    import time
    out = tmp_path / "r"
    p = subprocess.Popen([sys.executable, "-m", "dualtele", "run", CONFIGS / "paper" / "exp1_1khz.yaml",
                          "--out", out, "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and not ((out / "slave.csv").exists()
                                               and (out / "slave.csv").stat().st_size > 200_000):
            time.sleep(0.1)                   # a few thousand rows flushed: the run is under way
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "interrupted at t =" in err and "Traceback" not in err
    assert not (out / "metrics.json").exists()
    data = {n: np.loadtxt(out / f"{n}.csv", delimiter=",", skiprows=1) for n in ("m1", "m2", "slave")}
    lengths = {len(d) for d in data.values()}
    assert len(lengths) == 1 and lengths.pop() > 1000
    for d in data.values():
        assert np.isfinite(d).all()


def test_set_one_field_of_a_default_block(paper):
    """`--set slave.arm.gravity=true` on a file without an arm block changes that one field
    of the default arm (whose other fields are required), not the whole block."""
    from dualtele.config import DEFAULT_SLAVE_ARM
    cfg = paper("exp1", "slave.arm.gravity=true", "m1.device.dynamics=pinocchio")
    assert cfg.slave.arm.gravity is True
    assert cfg.slave.arm.model_copy(update={"gravity": False}) == DEFAULT_SLAVE_ARM
    assert cfg.m1.device.dynamics == "pinocchio" and cfg.m2.device.dynamics == "auto"
