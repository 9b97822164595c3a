"""Which control schemes the linear analyses model (docs/stability.md).

`dualtele stability` (continuous and `--sampled`), `dualtele passivity` and a sweep's
`--analytic` columns linearise the paper's law (analysis/hybrid.py, analysis/sampled.py):
their verdicts say nothing about a baseline scheme (docs/schemes.md), which declares no
linear model. `linear_model` is the one place that says which schemes have one; the free
response (analysis/freeresponse.py) is a simulation and needs none."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class LinearModel:
    """A scheme's linearisation, as the analyses use it."""
    scheme: str
    params: Callable            # config -> the parameters of the continuous loop and 3-port (analysis/hybrid.py)
    doc: str                    # where it is derived


def _paper_params(cfg):
    from dualtele.analysis.hybrid import params_from_config
    return params_from_config(cfg)


_PAPER = LinearModel("paper", _paper_params, "docs/stability.md")


def linear_model(scheme: str) -> LinearModel | None:
    """The linear model of `scheme`'s loop, or None (a scheme the analyses do not model)."""
    return _PAPER if scheme == "paper" else None


class NoLinearModel(ValueError):
    """A linear analysis asked of a scheme it does not model (the commands: exit status 2)."""


def require_model(scheme: str, command: str, instead: str = "") -> LinearModel:
    """`scheme`'s linear model, or NoLinearModel, the one message of `command` naming the
    scheme; `instead`: what the command can do for it (appended)."""
    model = linear_model(scheme)
    if model is None:
        raise NoLinearModel(f"{command}: the {scheme} scheme declares no linear model; the analysis models only the "
                            f"paper's scheme ({_PAPER.doc}){'; ' + instead if instead else ''}")
    return model
