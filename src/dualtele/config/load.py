"""Loading an experiment: YAML (with a float rule that reads `1e4`), dotted `--set`
overrides, validation with one message naming the file and every field at fault."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from dualtele.config.base import ConfigError
from dualtele.config.experiment import Experiment
from dualtele.config.keys import expand_key, schema_keys, suggestion
from dualtele.config.workspace import FieldProblem

def _fmt_validation(e: ValidationError, source: str) -> str:
    lines = []
    for err in e.errors():
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"]
        found = (err.get("ctx") or {}).get("error")
        if isinstance(found, FieldProblem):     # a whole-config check that knows its field
            loc, msg = ".".join(filter(None, (loc, found.loc))), found.msg
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not part of the schema)" + suggestion(_untagged(err["loc"]))
        lines.append(f"  {loc or '(top level)'}: {msg}")
    return f"{source}: invalid configuration:\n" + "\n".join(lines)


def _untagged(loc: tuple) -> str:
    """The dotted key as written, without the tags pydantic puts in the location of a block
    chosen by its `kind` (`m1.operator.force.x.sine.amplitud` -> `m1.operator.force.x.amplitud`)."""
    parts = [str(p) for p in loc]
    known = set(schema_keys())
    out: list[str] = []
    for p in parts[:-1]:
        if ".".join(out + [p]) in known:
            out.append(p)
    return ".".join(out + parts[-1:])


class _Loader(yaml.SafeLoader):
    """YAML 1.1's float rule misses `1e4`, `1.0e-5` without a sign, ...: accept them as numbers."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    __import__("re").compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", __import__("re").X),
    list("-+0123456789."))


MAX_DEPTH = 100   # deepest nesting of a config (the schema needs 5 levels)


class DuplicateKey(yaml.YAMLError):
    """A key given twice in one mapping (YAML would silently keep the later value)."""

    def __init__(self, key: str, first_line: int, second_line: int):
        super().__init__(f"duplicate key {key} (lines {first_line} and {second_line}): "
                         f"a key may appear once per block; remove one")
        self.key, self.first_line, self.second_line = key, first_line, second_line


def _check_unique_keys(root: yaml.Node | None) -> None:
    """Refuse a mapping that names a key twice, with the key's dotted path and both lines.
    Iterative, each node visited once (an alias shares its anchor's node); merge keys (`<<`)
    are exempt: overriding a merged key is what they are for."""
    stack, seen = [(root, "")], set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((c, f"{path}[{i}]") for i, c in enumerate(node.value))
        elif isinstance(node, yaml.MappingNode):
            first: dict = {}
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    name = f"{path}.{k.value}" if path else str(k.value)
                    if (k.tag, k.value) in first:
                        raise DuplicateKey(name, first[(k.tag, k.value)], k.start_mark.line + 1)
                    first[(k.tag, k.value)] = k.start_mark.line + 1
                    stack.append((v, name))
                else:
                    stack.append((v, path))


def yaml_load(text: str) -> Any:
    """Parse YAML; refuses a key given twice in one mapping (DuplicateKey) and absurd nesting
    (yaml.YAMLError) instead of exhausting the stack."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        _check_unique_keys(node)
        data = loader.construct_document(node) if node is not None else None
    except RecursionError:
        raise yaml.YAMLError("nested too deeply") from None
    finally:
        loader.dispose()
    if _depth(data) > MAX_DEPTH:
        raise yaml.YAMLError(f"nested more than {MAX_DEPTH} levels deep")
    return data


def _depth(x: Any) -> int:
    """Nesting depth of lists and mappings, iteratively (no recursion to exhaust)."""
    best, stack = 0, [(x, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            v = list(v.values())
        if isinstance(v, list):
            best = max(best, d)
            if d > MAX_DEPTH:
                return d
            stack.extend((c, d + 1) for c in v)
    return best


def parse_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected dotted.key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {item!r}: empty key")
    try:
        value = yaml_load(raw) if raw.strip() else None
    except DuplicateKey as e:
        raise ConfigError(f"--set {item!r}: {key}.{e.key} is given twice") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {item!r}: value is not valid YAML: {e}") from None
    return key, value


def set_dotted(data: dict, key: str, value: Any) -> None:
    """data[a][b][c] = value for key "a.b.c". A block the data does not have yet starts as its
    schema default (`--set slave.arm.gravity=true` changes one field of the default arm,
    whose other fields are required), or empty where the schema has no default block."""
    node = data
    parts = key.split(".")
    model: Any = Experiment
    for p in parts[:-1]:
        field = getattr(model, "model_fields", {}).get(p)
        model = field.annotation if field is not None else None
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = _default_block(field)
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {key}: {p!r} is not a block")
        node = nxt
    node[parts[-1]] = value


def _default_block(field: Any) -> dict:
    """The plain form of a block field's default (an empty block where it has none)."""
    if field is None or field.is_required():
        return {}
    default = field.get_default(call_default_factory=True)
    return default.model_dump(mode="json") if hasattr(default, "model_dump") else {}


def read_yaml(path: Path) -> dict:
    if not path.exists():
        raise ConfigError(f"{path}: no such config file")
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, not a config file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from None
    try:
        data = yaml_load(text)
    except DuplicateKey as e:
        raise ConfigError(f"{path}: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{path}: YAML syntax error{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{path}: the file is empty (an experiment needs at least a name; "
                          f"every other key has a default)")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys, got {type(data).__name__}")
    return data


def build_config(data: dict, source: str = "<config>", base_dir: Path | None = None) -> Experiment:
    try:
        return Experiment.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as e:
        raise ConfigError(_fmt_validation(e, source)) from None
    except (OSError, ValueError) as e:   # e.g. a CSV profile that cannot be read
        raise ConfigError(f"{source}: {e}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Experiment:
    """Read, override and validate an experiment file. Raises ConfigError naming file and field."""
    path = Path(path)
    data = read_yaml(path)
    data = copy.deepcopy(data)
    for item in overrides:
        k, v = parse_override(item)
        for key in expand_key(k):            # a shortcut (`d1`, `d`) as `--vary` takes it
            set_dotted(data, key, v)
    cfg = build_config(data, str(path), path.parent.resolve())
    cfg._base_dir = path.parent.resolve()
    return cfg
