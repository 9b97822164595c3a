"""The linear analyses model only the paper's scheme (analysis/models.py): `stability` and
`passivity` refuse a baseline scheme with one message (exit status 2) instead of printing the
paper law's verdict for it; `stability --simulate` judges any scheme's free response, a
simulation, and says that it has no linear analysis; a sweep's analytic columns of a
baseline point stay empty."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from dualtele.analysis.models import NoLinearModel, linear_model, require_model
from dualtele.cli import cli
from dualtele.schemes import registry

SCHEMES = registry.builtin_names()

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml"
BASELINES = [s for s in SCHEMES if s != "paper"]


def invoke(*args: str):
    return CliRunner().invoke(cli, [*args], catch_exceptions=True)


@pytest.mark.parametrize("scheme", BASELINES)
@pytest.mark.parametrize("cmd", [("stability",), ("stability", "--sampled"), ("stability", "--sampled", "--simulate"),
                                 ("passivity",)], ids=" ".join)
def test_an_analysis_refuses_a_scheme_it_does_not_model(cmd, scheme):
    r = invoke(cmd[0], str(SMOKE), *cmd[1:], "--set", f"scheme={scheme}")
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert isinstance(r.exception, SystemExit) and "Traceback" not in r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1, r.output                                   # one message, no verdict
    assert f"{cmd[0]}: the {scheme} scheme declares no linear model" in lines[0]
    assert "docs/stability.md" in lines[0]
    assert ("--simulate alone" in lines[0]) == (cmd[0] == "stability")


def test_the_paper_scheme_keeps_its_analyses():
    r = invoke("stability", str(SMOKE))
    assert r.exit_code == 0, r.output
    assert "(continuous closed loop)" in r.output and "STABLE" in r.output
    r = invoke("passivity", str(SMOKE))
    assert r.exit_code == 0 and "min eigenvalue of (H + H*)/2" in r.output, r.output


@pytest.mark.timeout(300)
def test_simulate_judges_a_baselines_free_response_and_says_it_has_no_linear_analysis():
    r = invoke("stability", str(SMOKE), "--simulate", "--set", "scheme=direct")
    assert r.exit_code == 0, (r.output, r.exception)
    first, *rest = r.output.strip().splitlines()
    assert "the direct scheme declares no linear model" in first and "free response only" in first
    assert "continuous closed loop" not in r.output and "agrees" not in r.output
    assert rest[0].startswith("free response (pulse on each master") and "STABLE" in rest[0]


def test_one_place_says_which_schemes_are_modelled():
    assert linear_model("paper") is not None and linear_model("paper") is registry.get("paper").model
    assert all(linear_model(s) is None for s in BASELINES)
    assert require_model("paper", "x") is linear_model("paper")
    with pytest.raises(NoLinearModel, match="x: the wave scheme declares no linear model"):
        require_model("wave", "x")


def test_a_sweeps_baseline_point_has_no_analytic_columns():
    from dualtele.analysis.points import ANALYTIC_COLUMNS, analytic_columns
    from dualtele.config import load_config
    assert analytic_columns(load_config(SMOKE, ["scheme=wave"])) == dict.fromkeys(ANALYTIC_COLUMNS)
