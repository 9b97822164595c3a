"""Shared helpers for the tests: configs built from the paper files with overrides."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture
def paper():
    from dualtele.config import load_config

    def _load(name: str, *overrides: str):
        return load_config(CONFIGS / "paper" / f"{name}.yaml", list(overrides))
    return _load
