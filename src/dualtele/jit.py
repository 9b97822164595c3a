"""Compiling the per-tick kernels: `@kernel` is numba's `njit` with an on-disk cache.

Why numba: the per-tick work is a few hundred floating-point operations on 2-vectors, where
numpy spends ~1 µs per call on dispatch; numba compiles the same Python source to machine
code (measured in `scripts/bench_kernels.py`), installs from a wheel without a compiler, and
runs the source unchanged as plain Python with `NUMBA_DISABLE_JIT=1` (debugging, coverage).

The cache: numba only notices a change to the file of the function it caches, not to the
kernels that function calls from other files. So the cache lives in a folder named after a
fingerprint of every kernel module's source (the files of `KERNEL_PACKAGES` and this one):
any edit to any of them starts a fresh cache. The folder is `$DUALTELE_CACHE_DIR`, else
`$XDG_CACHE_HOME/dualtele/kernels` (default `~/.cache/...`), so a read-only installation
still caches; where no folder is writable, the kernels compile at every start (a warning
says so). `NUMBA_CACHE_DIR`, if set, takes the place of the default root.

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
import time
from pathlib import Path

import numba
from numba.core import event as numba_event
from numba.core import types

PACKAGE = Path(__file__).resolve().parent
KERNEL_PACKAGES = ("control", "devices", "estimation", "safety", "nodes", "messages", "network", "batch", "transport",
                   "runtime")


def fingerprint() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    files = [PACKAGE / "jit.py", PACKAGE / "blocks.py"] + sorted(p for d in KERNEL_PACKAGES for p in (PACKAGE / d).glob("*.py"))
    for p in files:
        h.update(p.relative_to(PACKAGE).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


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
    d = root / fingerprint()
    if not d.is_dir() and _writable(d):
        _prune(root, keep=d)
    return d if _writable(d) else None


def _prune(root: Path, keep: Path, age_s: float = 7 * 86400) -> None:
    """Remove the caches of other source versions untouched for a week (each edit of a kernel
    module starts a new one; a user's upgrade leaves the old one behind)."""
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


# a cold compile's time as measured on 2 cores (README: the ranges and the load they were measured at)
COMPILE_S = "typically 40-90 s, longer on a loaded machine"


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
        return _one_version(numba.njit(cache=False, **opts)(fn))
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(CACHE_DIR)     # read when the dispatcher picks its cache locator
    try:
        return _one_version(numba.njit(cache=True, **opts)(fn))
    finally:
        numba.config.CACHE_DIR = saved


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
