"""The control scheme of an experiment (`scheme:`) and the parameters of the schemes
(`schemes:`), both from the schemes' own declarations (dualtele/schemes/, docs/extending.md):
`scheme` names a shipped or installed scheme, an importable module or a .py file relative to
the config (kept as the file's absolute path, so that a node process and a copied config
find it again); `schemes.<key>` is a block some scheme declares (only the selected scheme's
are used; the paper's own law keeps its parameters in the `m1`, `m2` and `slave` blocks).
Every shipped scheme's blocks and the selected one's are filled with their defaults, so a
run's config.yaml says every value it ran with."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, ValidationError

from dualtele.config.base import Q
from dualtele.schemes import registry
from dualtele.topology import NODES, ROLE, layout

SCHEME_DOC = ("control scheme: a shipped one (paper: the sliding-mode impedance law, eqs. 10-22; direct: force "
              "reflection without compensation; wave: wave variables on every channel; tdpa: direct with "
              "time-domain passivity control on every channel), an installed one, an importable module or a .py "
              "file relative to the config; docs/schemes.md, docs/extending.md")


class SchemeBlocks(BaseModel):
    """The schemes' config blocks by key (`schemes.slave_pd`, `schemes.wave`, ...): each
    validated against the model its scheme declares (unknown keys refused)."""
    model_config = ConfigDict(extra="allow", frozen=True)


def scheme_field():
    return Q("paper", "-", SCHEME_DOC)


def resolve_scheme(ref: str, base_dir: Path | None) -> str:
    """The reference the config keeps for `ref` (registry.resolve), its laws' index tables
    checked against its signals; ValueError naming the scheme."""
    try:
        out = registry.resolve(ref, base_dir)
    except registry.SchemeError as e:
        raise ValueError(str(e)) from None
    s = registry.get(out)
    for node in NODES:
        law = s.law(ROLE[node])
        try:
            law.index.build(layout(node, out), node)
        except ValueError as e:
            raise ValueError(f"scheme {s.name!r} ({s.source}): its {ROLE[node]} law {law.name!r}: {e}") from None
    return out


def declared_blocks(scheme: str | None, loaded: bool = False) -> dict[str, type]:
    """key -> model of every block a shipped or installed scheme or the selected one declares
    (`loaded`: and any other scheme this process has loaded, e.g. one a `compare` runs)."""
    out: dict[str, type] = {}
    schemes = [registry.get(n) for n in registry.available()] + ([registry.get(scheme)] if scheme else [])
    for s in schemes:
        for key, model in s.config.items():
            if out.setdefault(key, model) is not model:
                raise ValueError(f"schemes.{key} is declared by two schemes with different models")
    for s in registry.loaded() if loaded else ():
        for key, model in s.config.items():
            out.setdefault(key, model)           # (the selected scheme's model wins)
    return out


def scheme_blocks(raw, scheme: str | None) -> SchemeBlocks:
    """`schemes:` as given (a mapping, or SchemeBlocks) -> every given block validated against
    the model its scheme declares, the shipped and the selected scheme's missing ones at their
    defaults (`scheme` None: the config's scheme was refused, so a block
    only it would declare is not reported again)."""
    if isinstance(raw, SchemeBlocks):
        raw = {k: v for k, v in (raw.model_extra or {}).items()}
    if not isinstance(raw, dict):
        raise ValueError(f"schemes must be a mapping of blocks, got {type(raw).__name__}")
    defaults = declared_blocks(scheme)
    models = declared_blocks(scheme, loaded=True)
    unknown = sorted(set(raw) - set(models))
    if unknown and scheme is None:           # the scheme itself was refused: that is the one message
        raw = {k: v for k, v in raw.items() if k in models}
    elif unknown:
        raise ValueError(f"no scheme declares the block{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(map(repr, unknown))} (declared: {', '.join(sorted(models)) or 'none'})")
    out = {}
    for key, model in models.items():
        if key not in raw and key not in defaults:
            continue                             # another loaded scheme's block, not given: not filled in
        v = raw.get(key, {})
        if isinstance(v, model):
            out[key] = v
            continue
        try:
            out[key] = model.model_validate(v)
        except ValidationError as e:
            first = e.errors()[0]
            loc = ".".join(str(x) for x in first["loc"])
            raise ValueError(f"schemes.{key}{'.' + loc if loc else ''}: {first['msg']}") from None
    return SchemeBlocks(**out)
