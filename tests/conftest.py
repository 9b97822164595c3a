"""Shared helpers for the tests: configs built from the paper files with overrides, and
`require`, the one way a test depends on its environment (a driver, a package, root)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
AS_ROOT = "run the tests as root (.ci/run does in CI)"


def in_ci() -> bool:
    """`CI=true`: set by CI services and by .ci/run."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def require(condition, what: str, how_to_install: str | None) -> None:
    """A prerequisite of the calling test. Met: nothing happens. Missing, by hand: the test is
    skipped, saying `what` and how to get it. Missing under CI=true where `.ci/run` is meant
    to provide it (`how_to_install` given: a Debian package, root): the test FAILS with the
    same words, so that no feature goes untested in CI because its driver did not install.
    A prerequisite no install can provide (`how_to_install` None: a kernel without
    sch_netem, a container without the capability to mount) is skipped with its reason
    either way."""
    if condition:
        return
    if how_to_install is None:
        pytest.skip(what)
    if in_ci():
        pytest.fail(f"CI=true, and a prerequisite .ci/run should provide is missing: {what}; "
                    f"{how_to_install}", pytrace=False)
    pytest.skip(f"{what}; {how_to_install}")


@pytest.fixture
def paper():
    from dualtele.config import load_config

    def _load(name: str, *overrides: str):
        return load_config(CONFIGS / "paper" / f"{name}.yaml", list(overrides))
    return _load


@pytest.fixture(autouse=True, scope="session")
def _private_config_home(tmp_path_factory):
    """Nodes started by hand make their key file under $XDG_CONFIG_HOME on first use
    (docs/security.md): keep the tests' one out of the user's home."""
    import os
    old = os.environ.get("XDG_CONFIG_HOME")
    os.environ["XDG_CONFIG_HOME"] = str(tmp_path_factory.mktemp("config-home"))
    yield
    if old is None:
        os.environ.pop("XDG_CONFIG_HOME", None)
    else:
        os.environ["XDG_CONFIG_HOME"] = old
