"""Compiling the per-tick kernels: `@kernel` is numba's `njit` with an on-disk cache.

Why numba: the per-tick work is a few hundred floating-point operations on 2-vectors, where
numpy spends ~1 µs per call on dispatch; numba compiles the same Python source to machine
code (measured in `scripts/bench_kernels.py`), installs from a wheel without a compiler, and
runs the source unchanged as plain Python with `NUMBA_DISABLE_JIT=1` (debugging, coverage).

The cache follows the edit. numba keys a cached kernel on its own bytecode and invalidates it
when the file it is defined in changes, but it does not notice a change to a kernel it calls
from another file, nor to a constant it reads from one (a block's offsets). So each kernel's
cache key here also holds the fingerprint of its *source closure* (`closure_fingerprint`):
the bytecode of everything it calls, transitively, and the values of the globals it reads
(a block's offsets, a law's constants). Editing one law recompiles what calls that law and
nothing else; a comment, or a module no kernel calls (`analysis/`, `io/`), recompiles
nothing. The folder is `$DUALTELE_CACHE_DIR`, else `$XDG_CACHE_HOME/dualtele/kernels`
(default `~/.cache/...`), one sub-folder per numba version, so a read-only installation
still caches; where no folder is writable, the kernels compile at every start (a warning says
so). `NUMBA_CACHE_DIR`, if set, takes the place of the default root.

`specialize(kernel, NAME=value, ...)` is the one step, transformed: a copy of a kernel, and of
every kernel on its call paths that reads one of the names, with those globals bound to
other values (runtime/kernels.py binds a scheme's two laws into the node step this way, so a
run compiles only its scheme's laws). A copy is named and cached after its bindings.

A cold cache costs a compile of tens of seconds (README), which used to pass in silence: the first
kernel that has to be compiled (numba's "numba:compile" event fires on a cache miss only)
prints one line to stderr saying so, and `compile_finished()`, which the runners call once
their kernels are loaded, prints the seconds it took. Loading from the cache prints nothing.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import threading
import time
import types as pytypes
from pathlib import Path

import numba
import numpy as np
from numba.core import event as numba_event
from numba.core import types
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher
from numba.core.extending import _Intrinsic

PACKAGE = Path(__file__).resolve().parent


def _writable(d: Path) -> bool:
    """The folder exists or can be made, and this process may write in it (a read-only mount
    says no too)."""
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(d, os.W_OK | os.X_OK)


def cache_dir() -> Path | None:
    """Where compiled kernels are kept (None: nowhere writable, so no cache)."""
    base = os.environ.get("DUALTELE_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    if base:
        root = Path(base)
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "dualtele" / "kernels"
    d = root / f"numba-{numba.__version__}"
    if not d.is_dir() and _writable(d):
        _prune(root, keep=d)
    return d if _writable(d) else None


def _prune(root: Path, keep: Path, age_s: float = 7 * 86400) -> None:
    """Remove the caches of other numba versions (and the per-source-version folders of
    earlier releases) untouched for a week: a user's upgrade leaves the old one behind."""
    for old in root.iterdir():
        try:
            if old != keep and old.is_dir() and time.time() - old.stat().st_mtime > age_s:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


DISABLED = bool(int(os.environ.get("NUMBA_DISABLE_JIT", "0") or "0"))
CACHE_DIR = None if DISABLED else cache_dir()
if CACHE_DIR is None and not DISABLED:
    print("dualtele: no writable folder for the compiled kernels' cache (set DUALTELE_CACHE_DIR); "
          "they compile at every start", file=sys.stderr)


# a compile's time on 2 cores: a fresh cache ~35-40 s, a further scheme or an edited law ~15 s (README)
COMPILE_S = "typically 15-40 s, longer on a loaded machine"


def _stderr():
    """The process's own stderr: a command's captured output (`--json` in a test's runner)
    must not depend on whether the cache was warm."""
    return sys.__stderr__ or sys.stderr


class _CompileNotice(numba_event.Listener):
    """Announces the first kernel compile after a quiet spell and adds up the compile time
    (outermost compiles only: a kernel's callees compile inside its own compile)."""

    def __init__(self) -> None:
        self.depth, self.t0, self.seconds, self.pending = 0, 0.0, 0.0, False

    def on_start(self, event) -> None:
        if self.depth == 0:
            if not self.pending:
                where = (f"then cached in {CACHE_DIR}" if CACHE_DIR is not None
                         else "not cached: no writable cache folder")
                print(f"dualtele: compiling the control kernels (numba, once per source version: "
                      f"{COMPILE_S}; {where}) ...", file=_stderr(), flush=True)
                self.pending = True
            self.t0 = time.perf_counter()
        self.depth += 1

    def on_end(self, event) -> None:
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.t0


_NOTICE = _CompileNotice()


def compile_finished() -> None:
    """Say how long the kernels compiled since the last call took (nothing if none was)."""
    if _NOTICE.pending and _NOTICE.depth == 0:
        print(f"dualtele: kernels compiled in {_NOTICE.seconds:.1f} s", file=_stderr(), flush=True)
        _NOTICE.pending, _NOTICE.seconds = False, 0.0


if not DISABLED:
    numba_event.register("numba:compile", _NOTICE)
    import atexit
    atexit.register(compile_finished)          # a command whose runner does not call it


# --- the source closure of a kernel: what its cache key holds beyond numba's own key
_LEAF = (int, float, complex, bool, str, bytes, type(None))
_MEMO: dict[int, tuple[object, str]] = {}        # id(function) -> (function, fingerprint)


def _code_parts(code) -> tuple[list, set]:
    """A code object's bytecode and constants (nested code objects too: comprehensions,
    inner functions) as parts to hash, and every global or attribute name it reads."""
    parts, names = [code.co_code, repr(code.co_names).encode()], set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, pytypes.CodeType):
            p, n = _code_parts(c)
            parts += p
            names |= n
        else:
            parts.append(repr(c).encode())
    return parts, names


def _function(value):
    """The Python function behind a kernel or an intrinsic (what compiled code can call; a
    plain function is code numba does not compile, counted by its name), else None. With
    NUMBA_DISABLE_JIT=1 a kernel is its plain function."""
    if isinstance(value, Dispatcher):
        return value.py_func
    if isinstance(value, _Intrinsic):
        return value._defn
    if DISABLED and isinstance(value, pytypes.FunctionType) and value.__module__.split(".")[0] != "numpy":
        return value
    return None


def _value_part(value, names: set, depth: int = 0) -> bytes:
    """What a global read by a kernel contributes to its fingerprint: a function's (a
    kernel's) own closure fingerprint, a constant's repr (a block's offsets: a namedtuple of
    ints), an array's bytes, a module's attributes that the kernel names, else the object's
    qualified name (numpy's and numba's functions and types: their versions are in the key)."""
    fn = _function(value)
    if fn is not None:
        return closure_fingerprint(fn).encode()
    if isinstance(value, _LEAF) or (isinstance(value, tuple) and all(isinstance(v, _LEAF) for v in value)):
        return repr(value).encode()
    if isinstance(value, np.ndarray):
        return value.dtype.str.encode() + repr(value.shape).encode() + value.tobytes()
    if isinstance(value, pytypes.ModuleType):
        if depth > 0:
            return value.__name__.encode()
        return value.__name__.encode() + b"".join(
            n.encode() + _value_part(getattr(value, n), names, depth + 1)
            for n in sorted(names) if hasattr(value, n))
    if isinstance(value, tuple):
        return b"(" + b",".join(_value_part(v, names, depth + 1) for v in value) + b")"
    return f"{getattr(value, '__module__', '')}.{getattr(value, '__qualname__', type(value).__qualname__)}".encode()


def closure_fingerprint(fn) -> str:
    """A hash of `fn`'s bytecode and constants and, for every global it reads (and every
    closure cell), of that value: for a function called from it, its own closure fingerprint,
    transitively, and the qualified names (a cached kernel's environment is found again by its
    module's name). Comments and line numbers do not count; computed once per function."""
    hit = _MEMO.get(id(fn))
    if hit is not None and hit[0] is fn:
        return hit[1]
    _MEMO[id(fn)] = (fn, "cycle")               # a recursive call path hashes as a marker
    parts, names = _code_parts(fn.__code__)
    parts.append(f"{fn.__module__}.{fn.__qualname__}".encode())    # compiled code names its module (numba's
    g = fn.__globals__                                               # environments): same code elsewhere differs
    for n in sorted(names):
        if n in g:
            parts.append(n.encode() + b"=" + _value_part(g[n], names))
    for cell in fn.__closure__ or ():
        parts.append(_value_part(cell.cell_contents, names))
    h = hashlib.sha256(b"\0".join(parts)).hexdigest()[:16]
    _MEMO[id(fn)] = (fn, h)
    return h


class _ClosureCache(FunctionCache):
    """numba's per-function cache, keyed also on the kernel's source closure and its compile
    options (numba keys on the function's own bytecode, and drops the index when its file
    changes, but not when a callee in another file does)."""

    def __init__(self, py_func, options: str):
        super().__init__(py_func)
        self._options = options

    def _index_key(self, sig, codegen):
        sig_key, magic, own = super()._index_key(sig, codegen)
        return sig_key, magic, own + (closure_fingerprint(self._py_func), self._options, np.__version__)


def _cached(dispatcher, options: str):
    dispatcher._cache = _ClosureCache(dispatcher.py_func, options)
    return dispatcher


def kernel(fn=None, *, parallel: bool = False, nogil: bool = False, inline: bool = False):
    """`numba.njit(cache=True)` with the cache in `CACHE_DIR`; plain Python when disabled.
    `@kernel(parallel=True)`: numba's parallel mode, whose `numba.prange` loops run on its
    thread pool (`numba.get_num_threads()` threads); `nogil=True`: the caller's thread lets
    go of the interpreter lock while the kernel runs. `inline=True`: the kernel is typed inside
    each kernel that calls it (numba's `inline="always"`) instead of being compiled on its own
    and linked in: for glue that only one kernel calls (the lock-step loop's), whose own
    module would be optimised and turned into machine code once more for nothing (a cold compile's
    time goes mostly to optimising each kernel's module with everything it calls linked in).

    numpy's error model: a division by zero (a singular Jacobian) gives inf/NaN as numpy
    would, for the divergence check to report, instead of raising inside the tick."""
    if fn is None:
        return lambda f: kernel(f, parallel=parallel, nogil=nogil, inline=inline)
    if DISABLED:
        return numba.njit(fn)
    opts = dict(error_model="numpy", parallel=parallel, nogil=nogil, inline="always" if inline else "never")
    if CACHE_DIR is None:
        out = _one_version(numba.njit(cache=False, **opts)(fn))
    else:
        with _BIND_LOCK:                                 # (specialize may run on a batch's threads)
            saved = numba.config.CACHE_DIR
            numba.config.CACHE_DIR = str(CACHE_DIR)     # read when the dispatcher picks its cache locator
            try:
                out = _cached(_one_version(numba.njit(cache=True, **opts)(fn)), repr(sorted(opts.items())))
            finally:
                numba.config.CACHE_DIR = saved
    _OPTIONS[id(out)] = (out, dict(parallel=parallel, nogil=nogil, inline=inline))
    return out


_OPTIONS: dict[int, tuple[object, dict]] = {}       # id(kernel) -> (kernel, its decorator's options)


def _one_version(dispatcher):
    """Compile a kernel called from another kernel once per argument types, not once per
    constant: numba types a constant argument (`hist_add(H, A, H_DELAY, ...)`, a node's number)
    as its literal value first, and compiles the callee, with everything it calls linked in
    and optimised again, for each value. A cold compile of the lock-step loop built its
    per-node tick three times (nodes 0, 1, 2) and the histogram update six. So no kernel here
    may take an argument that must be a compile-time constant (a tuple's index, `literally`)."""
    template = dispatcher.get_call_template

    def get_call_template(args, kws):
        return template(tuple(types.unliteral(a) for a in args), {k: types.unliteral(v) for k, v in kws.items()})

    dispatcher.get_call_template = get_call_template
    return dispatcher


# --- one step, transformed: a kernel with some globals bound to other values
_SPECIAL: dict[tuple, object] = {}
_BIND_LOCK = threading.RLock()       # the batched runner's threads bind the same kernels at once


def _reads(fn, names: frozenset, seen: dict) -> bool:
    """Whether `fn`, or a function on one of its call paths, reads one of `names` as a global."""
    key = id(fn)
    if key in seen:
        return seen[key]
    seen[key] = False
    _, read = _code_parts(fn.__code__)
    hit = bool(read & names & fn.__globals__.keys())
    if not hit:
        for n in read & fn.__globals__.keys():
            callee = _function(fn.__globals__[n])
            if callee is not None and callee.__module__ != "numba" and _reads(callee, names, seen):
                hit = True
                break
    seen[key] = hit
    return hit


def _binding_tag(bindings: dict) -> str:
    """A name for a set of bindings, the same in every process: the compiled symbols of a copy
    are named after its qualified name, and two copies compiled in two processes under one name
    (numba numbers functions per process) would be taken for one another when both are loaded
    from the cache into a third."""
    h = hashlib.sha256()
    for n in sorted(bindings):
        h.update(n.encode() + b"=" + _value_part(bindings[n], set()))
    return h.hexdigest()[:10]


def specialize(kern, **bindings):
    """A copy of kernel `kern` in which each global NAME reads `bindings[NAME]`: every kernel
    on its call paths that reads one of the names is copied too (with the copies of its
    callees), the others are shared. The copy compiles and caches as a kernel of its own
    (same decorator options) under a name of its own (`_binding_tag`); the same kernel and
    bindings give the same copy (one copy, whichever thread asks first)."""
    with _BIND_LOCK:
        return _specialize(kern, bindings)


def _specialize(kern, bindings: dict):
    key = (id(kern),) + tuple(sorted((n, id(v)) for n, v in bindings.items()))
    if key in _SPECIAL:
        return _SPECIAL[key]
    fn = _function(kern)
    names = frozenset(bindings)
    seen: dict = {}
    if not _reads(fn, names, seen):
        raise ValueError(f"specialize: {fn.__qualname__} reads none of {sorted(names)}")
    g = dict(fn.__globals__)
    _, read = _code_parts(fn.__code__)
    for n in read & g.keys():
        if n in bindings:
            g[n] = bindings[n]
        else:
            callee = _function(g[n])
            if callee is not None and _reads(callee, names, seen) and not isinstance(g[n], _Intrinsic):
                g[n] = _specialize(g[n], bindings)
    copy = pytypes.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = f"{fn.__qualname__}__{_binding_tag(bindings)}"
    copy.__module__, copy.__doc__ = fn.__module__, fn.__doc__
    opts = _OPTIONS.get(id(kern), (None, {}))[1] if not DISABLED else {}
    out = copy if DISABLED else kernel(copy, **opts)
    _SPECIAL[key] = out
    _SPECIAL[key + ("keep",)] = (kern, tuple(bindings.values()))    # the ids above stay theirs
    return out
