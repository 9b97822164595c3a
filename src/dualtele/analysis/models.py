"""Which control schemes the linear analyses model (docs/stability.md).

`dualtele stability` (continuous and `--sampled`), `dualtele passivity` and a sweep's
`--analytic` columns linearise the paper's law (analysis/hybrid.py, analysis/sampled.py):
their verdicts say nothing about a baseline scheme (docs/schemes.md), which declares no
linear model. A scheme's declaration says whether it has one (`model`); the free response
(analysis/freeresponse.py) is a simulation and needs none."""

from __future__ import annotations

from dualtele.schemes import registry
from dualtele.schemes.registry import LinearModel


def linear_model(scheme: str) -> LinearModel | None:
    """The linear model `scheme` declares (schemes/registry.py), or None: the analyses refuse it."""
    return registry.get(scheme).model


class NoLinearModel(ValueError):
    """A linear analysis asked of a scheme it does not model (the commands: exit status 2)."""


def require_model(scheme: str, command: str, instead: str = "") -> LinearModel:
    """`scheme`'s linear model, or NoLinearModel, the one message of `command` naming the
    scheme; `instead`: what the command can do for it (appended)."""
    model = linear_model(scheme)
    if model is None:
        with_model = [s.name for s in registry.load_all() if s.model is not None]
        raise NoLinearModel(f"{command}: the {registry.name_of(scheme)} scheme declares no linear model; the analysis "
                            f"models {', '.join(with_model)} (docs/stability.md){'; ' + instead if instead else ''}")
    return model
