"""The control schemes: each one module that declares a `Scheme`, found by its name.

A scheme (docs/extending.md) is one declaration: its name, its signals per role (topology.py's
`Signal`s, wire format and records derive from them), its config blocks (pydantic models under
`schemes.<key>`), its master and slave laws (nodes/common.py `Law`s: compiled ticks over
declared blocks), what its report plots, its colour and, optionally, its linear model for the
stability analyses. Nothing in the framework lists schemes: they come from

- the modules of this package (`dualtele.schemes.<name>`: the paper's and the baselines;
  a module whose name starts with `_` is a helper, not a scheme);
- installed packages' entry points in the group `dualtele.schemes` (name = "pkg.module");
- a config's `scheme:`, naming an importable module (`mylab.pp`) or a Python file (`pp.py`,
  relative to the config's folder), which declares `SCHEME = Scheme(...)`.

`resolve(ref, base_dir)` loads a scheme by any of these and returns the reference to keep in
the config (a name, a module, or a file's absolute path); `get(ref)` the declaration. This
module imports no scheme at import time: the layers below (topology.py, the codec) look a
scheme up here when they are called.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import pkgutil
import re
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

GROUP = "dualtele.schemes"          # the entry-point group of installed schemes
MAX_WIRE = 126                      # kinds 1 + 2 w and 2 + 2 w fit in the header's byte
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")


class SchemeError(ValueError):
    """A scheme that cannot be found or whose declaration is wrong: the message names it."""


@dataclass(frozen=True)
class Panel:
    """The scheme's own row of the run figure (io/figures.py): one of the slave's 2-wide
    signals, its legend (TeX) and the y label's words (the unit comes from the signal)."""
    signal: str
    label: str
    name: str


@dataclass(frozen=True)
class LinearModel:
    """A scheme's linearisation for `stability`, `stability --sampled`, `passivity` and a
    sweep's analytic columns: `params(cfg)` -> the continuous loop's and the 3-port's
    parameters (analysis/hybrid.py `Params`), a callable or a "module:function" reference (the
    analyses sit above the schemes); `doc`: where it is derived."""
    params: Callable | str
    doc: str

    def parameters(self, cfg):
        fn = self.params
        if isinstance(fn, str):
            mod, _, name = fn.partition(":")
            fn = getattr(importlib.import_module(mod), name)
        return fn(cfg)


@dataclass(frozen=True)
class Scheme:
    """One control scheme's declaration (see the module's docstring). `wire`: the stable id
    of its messages' kinds (None: derived from the name, the same on every machine); `config`:
    key -> pydantic model of each block it reads under `schemes:`; `panel`: the report's
    scheme-specific panel; `model`: the linear model `stability`/`passivity` use (None: they
    refuse the scheme)."""
    name: str
    doc: str
    signals: Mapping[str, tuple]
    master: Any
    slave: Any
    panel: Panel
    wire: int | None = None
    config: Mapping[str, type] = field(default_factory=dict)
    colour: str = ""
    model: LinearModel | None = None
    source: str = ""

    @property
    def wire_id(self) -> int:
        if self.wire is not None:
            return self.wire
        return 8 + zlib.crc32(self.name.encode()) % (MAX_WIRE - 8)      # 0-7 are the shipped ones'

    def law(self, role: str):
        return self.master if role == "master" else self.slave


# role -> (params, state, index) every law of that role extends (nodes/common.py fills it):
# the shared kernels around a law read those fields at their offsets
ROLE_BLOCKS: dict[str, tuple] = {}
_BY_REF: dict[str, Scheme] = {}      # a loaded scheme by every reference it was loaded by
_BY_NAME: dict[str, Scheme] = {}


def _check(s: Scheme, where: str) -> Scheme:
    def bad(msg: str) -> SchemeError:
        return SchemeError(f"scheme {s.name!r} ({where}): {msg}")
    if not isinstance(s.name, str) or not _NAME.match(s.name):
        raise SchemeError(f"scheme {s.name!r} ({where}): a name is lower-case letters, digits and _")
    if set(s.signals) != {"master", "slave"}:
        raise bad(f"signals declares roles {sorted(s.signals)}, not master and slave")
    for role in ("master", "slave"):
        law = s.law(role)
        if law is None or getattr(law, "role", None) != role or not callable(getattr(law, "tick", None)):
            raise bad(f"declares no {role} law (a dualtele.plugin.Law with role {role!r} and a tick kernel)")
        if not hasattr(law.tick, "py_func") and os.environ.get("NUMBA_DISABLE_JIT", "0") in ("", "0"):
            raise bad(f"the {role} law {law.name!r}: its tick is not a @kernel (dualtele.plugin.kernel)")
        for what, base in zip(("params", "state", "index"), ROLE_BLOCKS.get(role, ())):
            mine = getattr(law, what)
            have = getattr(mine, "fields", None) or getattr(mine, "entries", ())
            want = getattr(base, "fields", None) or getattr(base, "entries", ())
            if tuple(have[:len(want)]) != tuple(want):
                raise bad(f"the {role} law {law.name!r}: its {what} block must extend the role's shared one "
                          f"({base.title}: `{base.title.split()[0].upper()}_{what.upper()}.extend(...)`), whose "
                          f"fields the shared kernels read at their offsets")
        names = [sig.name for sig in s.signals[role]]
        if not names or names[0] != "t":
            raise bad(f"the {role}'s first signal must be t (topology.T)")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise bad(f"the {role} declares {dup} twice")
    if not 0 <= s.wire_id <= MAX_WIRE:
        raise bad(f"wire id {s.wire_id} is not in 0..{MAX_WIRE}")
    return s


def _register(s: Scheme, ref: str, where: str) -> Scheme:
    s = _check(s, where)
    taken = {n: f"dualtele.schemes.{n}" for n in builtin_names()} | installed()
    if s.name in taken and ref not in (s.name, taken[s.name]):     # (its own module by its dotted name is fine)
        raise SchemeError(f"scheme {s.name!r} is declared twice: {taken[s.name]} and {where} (rename the latter)")
    if s.name in _BY_NAME and _BY_NAME[s.name].source != s.source:
        raise SchemeError(f"scheme {s.name!r} is declared twice: {_BY_NAME[s.name].source} and {where}")
    for other in _BY_NAME.values():
        if other.name != s.name and other.wire_id == s.wire_id:
            raise SchemeError(f"schemes {other.name!r} ({other.source}) and {s.name!r} ({where}) have the same wire "
                              f"id {s.wire_id}: set `wire=` in one of them")
    _BY_NAME[s.name] = s
    _BY_REF[ref] = _BY_REF[s.name] = s
    return s


def _from_module(mod, where: str) -> Scheme:
    s = getattr(mod, "SCHEME", None)
    if not isinstance(s, Scheme):
        raise SchemeError(f"{where} declares no scheme (a module-level SCHEME = Scheme(...))")
    if not s.source:
        object.__setattr__(s, "source", where)
    return s


def _failed(where: str, e: Exception) -> SchemeError:
    """A scheme module that raised on import: one message, the line of its own file."""
    tb, line = e.__traceback__, ""
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.endswith(".py") and "importlib" not in tb.tb_frame.f_code.co_filename:
            line = f" ({tb.tb_frame.f_code.co_filename}, line {tb.tb_lineno})"
        tb = tb.tb_next
    if isinstance(e, SyntaxError):
        line = f" ({e.filename}, line {e.lineno})"
    return SchemeError(f"scheme {where} failed to load: {type(e).__name__}: {e}{line}")


def _import(module: str) -> Scheme:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            raise SchemeError(f"no scheme module {module!r}") from None
        raise _failed(module, e) from None
    except Exception as e:
        raise _failed(module, e) from None
    return _from_module(mod, module)


def _load_file(path: Path) -> Scheme:
    if not path.is_file():
        raise SchemeError(f"scheme file {path}: no such file")
    stem = re.sub(r"\W", "_", path.stem)
    name = f"dualtele_scheme_{zlib.crc32(str(path).encode()):08x}_{stem}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod             # numba's cache and pickling find the module by name
        try:
            spec.loader.exec_module(mod)
        except Exception as e:
            del sys.modules[name]
            raise _failed(str(path), e) from None
        except BaseException:
            del sys.modules[name]
            raise
    return _from_module(sys.modules[name], str(path))


def builtin_names() -> tuple[str, ...]:
    """The schemes this package ships: its modules (nothing lists them by hand)."""
    here = Path(__file__).parent
    return tuple(sorted(m.name for m in pkgutil.iter_modules([str(here)])
                        if m.name != "registry" and not m.name.startswith("_")))


def installed() -> dict[str, str]:
    """Entry points of the `dualtele.schemes` group: name -> module."""
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=GROUP)}


def resolve(ref: str, base_dir: Path | None = None) -> str:
    """Load the scheme `ref` names (a shipped or installed scheme's name, a module, or a .py
    file relative to base_dir) -> the reference a config keeps: the name for a shipped or
    installed scheme, the module, or the file's absolute path. SchemeError if none."""
    if ref in _BY_REF:
        return ref
    if ref in builtin_names():
        _register(_import(f"dualtele.schemes.{ref}"), ref, f"dualtele.schemes.{ref}")
        return ref
    eps = installed()
    if ref in eps:
        _register(_import(eps[ref]), ref, f"entry point {ref} = {eps[ref]}")
        return ref
    if ref.endswith(".py") or "/" in ref:
        p = Path(ref).expanduser()
        p = (base_dir / p if base_dir is not None and not p.is_absolute() else p).resolve()
        key = str(p)
        if key not in _BY_REF:
            _register(_load_file(p), key, key)
        return key
    if re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)+", ref):
        _register(_import(ref), ref, ref)
        return ref
    raise SchemeError(f"unknown scheme {ref!r}: one of {', '.join(available())}, an importable module "
                      f"(mylab.schemes.pp) or a .py file (docs/extending.md)")


def get(ref: str) -> Scheme:
    """The declaration of a loaded (or shipped, or installed) scheme by its reference or name."""
    s = _BY_REF.get(ref)
    if s is None:
        s = _BY_REF[resolve(ref)]
    return s


def available() -> tuple[str, ...]:
    """The names of every scheme that can be named without a path: shipped and installed."""
    return tuple(dict.fromkeys(builtin_names() + tuple(installed())))


def load_all() -> tuple[Scheme, ...]:
    """Every shipped and installed scheme, loaded (and any loaded by path or module)."""
    for n in available():
        resolve(n)
    return tuple(_BY_NAME.values())


def loaded() -> tuple[Scheme, ...]:
    return tuple(_BY_NAME.values())


def name_of(ref: str) -> str:
    """A scheme's name (what tables, folders and messages show) from its reference."""
    return get(ref).name
