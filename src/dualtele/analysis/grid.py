"""The grid of a sweep: ``--vary KEY=SPEC`` axes, the points, and how a point's values are
written to and read back from the CSV (the identity that resuming relies on).

* KEY is a dotted config key (``env.K_e``, ``scheme``) or a shortcut (``d1``, ``d2``, ``d3``
  for ``delays.d1`` ..., ``d`` for all three delays at once: config/keys.py's table, which
  ``--set`` takes too); SPEC is ``start:stop:step`` (stop included within float tolerance) or a
  list ``a,b,c`` (one value is a list of one).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import yaml

from dualtele.config.keys import expand_key     # the shortcuts `--set` takes too


class SweepError(ValueError):
    """A bad --vary specification or an unusable output folder (exit status 2)."""


@dataclass(frozen=True)
class Axis:
    key: str          # full dotted key
    label: str        # as the user wrote it
    values: tuple
    also: tuple = ()  # further keys set to the same value (a linked shorthand)

    @property
    def keys(self) -> tuple[str, ...]:
        return (self.key, *self.also)


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise SweepError(f"--vary {what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise SweepError(f"--vary {what}: {text!r} is not finite")
    return v


def _clean(v: float) -> float | int:
    """Round away float noise of ``start + i*step`` (12 significant digits)."""
    r = float(f"{v:.12g}")
    return int(r) if r.is_integer() and abs(r) < 2**53 else r


def parse_vary(item: str) -> Axis:
    """``KEY=start:stop:step`` or ``KEY=a,b,c`` -> Axis."""
    if "=" not in item:
        raise SweepError(f"--vary {item!r}: expected KEY=start:stop:step or KEY=a,b,c")
    label, spec = (x.strip() for x in item.split("=", 1))
    if not label:
        raise SweepError(f"--vary {item!r}: empty key")
    if not spec:
        raise SweepError(f"--vary {item!r}: no values")
    key, *also = expand_key(label)          # `d`: one axis setting several keys
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepError(f"--vary {item!r}: a range is start:stop:step")
        a, b, st = (_number(x, item) for x in parts)
        if st <= 0:
            raise SweepError(f"--vary {item!r}: step must be > 0")
        if b < a:
            raise SweepError(f"--vary {item!r}: stop must be >= start")
        n = int(math.floor((b - a) / st * (1 + 1e-12) + 1e-9)) + 1
        if n > 100_000:
            raise SweepError(f"--vary {item!r}: {n} values is too many")
        values = tuple(_clean(a + i * st) for i in range(n))
    else:
        vals = []
        for tok in spec.split(","):
            tok = tok.strip()
            if not tok:
                raise SweepError(f"--vary {item!r}: empty list element")
            try:
                v = yaml.safe_load(tok)
            except yaml.YAMLError:
                v = tok
            vals.append(_clean(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
        values = tuple(vals)
    if len(set(map(repr, values))) != len(values):
        raise SweepError(f"--vary {item!r}: repeated values")
    return Axis(key, label, values, tuple(also))


def grid(axes: list[Axis]) -> list[tuple]:
    keys = [k for a in axes for k in a.keys]
    if len(set(keys)) != len(keys):
        raise SweepError("--vary: the same key is varied twice")
    return list(itertools.product(*(a.values for a in axes)))


def point_key(values) -> tuple[str, ...]:
    """The identity of a point in the CSV: its parameter values as text."""
    return tuple(format_value(v) for v in values)


def format_value(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return repr(_clean(v))
    return str(v)


def parse_cell(text: str):
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return _clean(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
