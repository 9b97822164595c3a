"""docs/config.md's field reference, generated from the schema (`dualtele schema --markdown`)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from dualtele.config.experiment import Experiment
from dualtele.config.schemes import SchemeBlocks, declared_blocks

def schema_markdown() -> str:
    """The field reference of docs/config.md, generated from the schema."""
    out: list[str] = []

    def walk(model: type[BaseModel], prefix: str) -> None:
        rows = []
        subs = []
        for name, f in model.model_fields.items():
            ann = f.annotation
            key = f"{prefix}{name}"
            sub = _submodel(ann)
            if sub is SchemeBlocks:              # each scheme's own blocks (schemes/, docs/extending.md)
                subs.extend((m, f"{key}.{k}.") for k, m in _blocks(sub).items())
                continue
            if sub is not None:
                subs.append((sub, key + "."))
                continue
            unit = (f.json_schema_extra or {}).get("unit", "-") if isinstance(f.json_schema_extra, dict) else "-"
            default = "required" if f.is_required() else repr(f.get_default(call_default_factory=True))
            if len(default) > 40:
                default = default[:37] + "..."
            rows.append(f"| `{key}` | {unit} | {default} | {f.description or ''} |")
        if rows:
            out.append(f"\n### `{prefix.rstrip('.') or '(top level)'}`\n")
            out.append("| key | unit | default | meaning |\n|---|---|---|---|")
            out.extend(rows)
        for sub, p in subs:
            walk(sub, p)

    walk(Experiment, "")
    return "\n".join(out) + "\n"


def _blocks(model) -> dict:
    """A model's sub-blocks by key: its fields' models, or every scheme's declared block."""
    if model is SchemeBlocks:
        return declared_blocks(None)
    return {}


def field_unit(key: str) -> str | None:
    """The unit the schema declares for the dotted `key` ("-" for a dimensionless one), or None
    where the key names no field with a unit (a block, an unknown key, a field inside a union)."""
    model: Any = Experiment
    parts = key.split(".")
    for p in parts[:-1]:
        if model is SchemeBlocks:
            model = _blocks(model).get(p)
        else:
            f = getattr(model, "model_fields", {}).get(p)
            model = _submodel(f.annotation) if f is not None else None
        if model is None:
            return None
    f = getattr(model, "model_fields", {}).get(parts[-1])
    extra = f.json_schema_extra if f is not None else None
    return extra.get("unit") if isinstance(extra, dict) else None


def _submodel(ann: Any) -> type[BaseModel] | None:
    try:
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            return ann
    except TypeError:
        pass
    return None
