"""The package's import structure, read with `ast` (nothing is imported): no import circle,
and no import of a higher layer from a lower one, at module level or inside a function.

The layers follow the data flow, lowest first: what a layer's modules may import is its own
layer and those below it. `jit` (the kernel cache), `units` and `early` (the signals held while
the command starts) sit at the bottom with the declarations; the console script `entry` and
every subsystem's `commands` module (command registration) at the top with the CLI. `io` sits
below the runners and the transport because they write through it (the recorder, the channel
statistics); the report that reads a run back (`runtime.report`) sits with the analysis.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = "dualtele"

# lowest first; a name is a subpackage or a top-level module of the package. A module may be
# placed on its own (a dotted name): the most specific name that matches a module decides.
LAYERS: list[tuple[str, ...]] = [
    ("__init__", "topology", "blocks", "csvtable", "config", "jit", "units", "early",    # declarations, the kernel cache, start-up
     "schemes.registry"),                                               # the schemes' lookup (imports no scheme)
    ("messages", "estimation", "control", "devices", "safety"),       # the per-tick cores
    ("network",),                                                     # the channel models and their statistics
    ("io",),                                                          # files: the recorder, metrics, figures
    ("transport",),                                                   # the delay shim, Zenoh
    ("nodes", "schemes", "plugin"),                                   # the laws, the schemes that declare them
    ("batch", "runtime"),                                             # the runners
    ("analysis", "viz", "runtime.report"),                            # what is made of the runs
    ("cli", "entry", "__main__", "runtime.commands", "analysis.commands", "viz.commands", "transport.commands",
     "transport.netem_commands", "devices.commands"),                                     # the command line and its commands
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(node: ast.ImportFrom, mod: str, is_pkg: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def own_imports() -> dict[str, list[tuple[int, str]]]:
    """Per own module, the own modules it imports (line, module), at any depth of the file."""
    files = sorted((SRC / PKG).rglob("*.py"))
    mods = {module_name(f): f for f in files}

    def target(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    out: dict[str, list[tuple[int, str]]] = {}
    for mod, f in mods.items():
        is_pkg = f.name == "__init__.py"
        found = []
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, mod, is_pkg)
                names = [f"{base}.{a.name}" for a in node.names] + [base]
            for n in names:
                t = target(n) if n.split(".")[0] == PKG else None
                if t is not None and t != mod:
                    found.append((node.lineno, t))
                    break            # `from a.b import c`: c a module or a name, one edge either way
        out[mod] = found
    return out


def layer_of(mod: str) -> int:
    rel = mod[len(PKG) + 1:] if mod != PKG else "__init__"
    best, depth = None, -1
    for i, names in enumerate(LAYERS):
        for n in names:
            if (rel == n or rel.startswith(n + ".")) and n.count(".") > depth:
                best, depth = i, n.count(".")
    assert best is not None, f"{mod} is in no layer of tests/test_imports.py: place it"
    return best


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    imports = own_imports()
    graph = {m: {t for _, t in e} for m, e in imports.items()}
    assert circles(graph) == []


def test_no_import_runs_up_a_layer():
    imports = own_imports()
    up = [f"{m}:{line} imports {t} (layer {layer_of(t)} above {layer_of(m)})"
          for m, e in sorted(imports.items()) for line, t in e if layer_of(t) > layer_of(m)]
    assert up == []


def test_the_scan_sees_imports():
    """The scan itself: it finds a module-level and a function-level import of known modules."""
    imports = own_imports()
    assert (f"{PKG}.topology" in {t for _, t in imports[f"{PKG}.nodes.common"]}
            or f"{PKG}.topology" in {t for _, t in imports[f"{PKG}.runtime.loop"]})
    assert f"{PKG}.io.outputs" in {t for _, t in imports[f"{PKG}.runtime.lockstep"]}   # inside a function
    assert circles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
