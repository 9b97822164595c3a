"""The dotted names of the schema's keys as the command line speaks them: the shortcuts that
`--set` and `--vary` both accept (one table), every key the schema has, and the "did you mean"
for a key it does not have (difflib over those names)."""

from __future__ import annotations

import difflib
import functools
import types
import typing
from typing import Any

from pydantic import BaseModel

from dualtele.config.experiment import Experiment

# shortcut -> the full keys it sets (more than one: all of them to the same value)
SHORTCUTS: dict[str, tuple[str, ...]] = {
    "d1": ("delays.d1",),
    "d2": ("delays.d2",),
    "d3": ("delays.d3",),
    "d": ("delays.d1", "delays.d2", "delays.d3"),
}


def expand_key(key: str) -> tuple[str, ...]:
    """The full dotted keys a command-line key stands for (itself unless it is a shortcut)."""
    return SHORTCUTS.get(key, (key,))


def _models(ann: Any) -> list[type[BaseModel]]:
    """The schema blocks an annotation can hold (through Optional, unions and Annotated)."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    if typing.get_origin(ann) is typing.Annotated:
        return _models(typing.get_args(ann)[0])
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        return [m for a in typing.get_args(ann) for m in _models(a)]
    return []


@functools.cache
def schema_keys() -> tuple[str, ...]:
    """Every dotted key of the schema, blocks included (`timing`, `timing.Ts`, ...); a field
    that takes one of several blocks (a profile's kinds) lists the fields of each."""
    keys: list[str] = []
    stack: list[tuple[type[BaseModel], str]] = [(Experiment, "")]
    seen: set[tuple[type, str]] = set()
    while stack:
        model, prefix = stack.pop()
        if (model, prefix) in seen:
            continue
        seen.add((model, prefix))
        for name, f in model.model_fields.items():
            key = prefix + name
            if key not in keys:
                keys.append(key)
            stack.extend((m, key + ".") for m in _models(f.annotation))
    return tuple(keys)


def _close(word: str, names: list[str], n: int, cutoff: float) -> list[str]:
    """difflib's close matches, ignoring case (`tss` is close to `Ts`)."""
    low = {}
    for w in names:
        low.setdefault(w.lower(), w)
    return [low[m] for m in difflib.get_close_matches(word.lower(), list(low), n=n, cutoff=cutoff)]


def did_you_mean(key: str) -> list[str]:
    """The up to three known keys (or shortcuts) closest to an unknown dotted key: a sibling
    (same block) whose name is close, else a key close in full, else keys elsewhere whose
    last part is close to its last part (`K_e` -> `env.K_e`)."""
    names = list(schema_keys()) + list(SHORTCUTS)
    parent, _, last = key.rpartition(".")
    siblings = {k.rpartition(".")[2]: k for k in names if k.rpartition(".")[0] == parent}
    near = [siblings[m] for m in _close(last, list(siblings), 3, 0.6)]
    if near:
        return near
    near = _close(key, names, 3, 0.75)
    if near:
        return near
    by_last: dict[str, list[str]] = {}
    for k in names:
        by_last.setdefault(k.rpartition(".")[2], []).append(k)
    best = _close(last, list(by_last), 1, 0.75)
    return sorted(by_last[best[0]], key=lambda k: (k.count("."), k))[:3] if best else []


def suggestion(key: str) -> str:
    """"; did you mean a, b or c?" for an unknown key, "" when nothing is close."""
    near = did_you_mean(key)
    if not near:
        return ""
    return "; did you mean " + (near[0] if len(near) == 1 else ", ".join(near[:-1]) + " or " + near[-1]) + "?"
