"""The compiled per-tick kernels: the same source uncompiled computes the same run, the kernel
cache lives outside the package and is reused, follows the edit (each kernel's key is its
source closure) and keeps each scheme's step apart, a machine with nowhere to cache still
runs, and the Pinocchio fallback computes what the closed form does."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIGS, require
from dualtele.config import load_config
from dualtele.runtime.lockstep import run

CASE = (str(CONFIGS / "paper" / "exp2_soft_1khz.yaml"), ["timing.duration=1.0", "output.figures=false"])
DUMP = """
import sys, numpy as np
from dualtele.config import load_config
from dualtele.runtime.lockstep import run
sets = sys.argv[3:]
schemes = [a.split("=", 1)[1] for a in sets if a.startswith("scheme=")] or ["paper"]
rest = [a for a in sets if not a.startswith("scheme=")]
out = {}
for sc in schemes:
    r = run(load_config(sys.argv[1], rest + [f"scheme={sc}"]))
    out.update({f"{sc}:{n}/{c}": v for n, d in r.data.items() for c, v in d.items()})
np.savez(sys.argv[2], **out)
"""


def _run_subprocess(tmp_path: Path, env: dict, name: str, *schemes: str) -> tuple[dict, str]:
    """CASE run in a process of its own under each scheme (paper alone by default): its columns
    as `<scheme>:<node>/<column>` (a single paper run: `<node>/<column>`), and its stderr."""
    out = tmp_path / f"{name}.npz"
    p = subprocess.run([sys.executable, "-c", DUMP, CASE[0], str(out), *CASE[1], *(f"scheme={s}" for s in schemes)],
                       env={**os.environ, **env}, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    with np.load(out) as z:
        got = {k: z[k] for k in z.files}
    if not schemes:
        got = {k.removeprefix("paper:"): v for k, v in got.items()}
    return got, p.stderr


def _flat(data: dict) -> dict:
    return {f"{n}/{c}": v for n, d in data.items() for c, v in d.items()}


def _assert_same_run(a: dict, b: dict, rel: float) -> None:
    """Every column within rel of its range, or 1e-15 (a few units in the last place of the
    quantities a column is computed from: positions from home carry the rounding of the home
    coordinates, ~3e-17 m, in a column that barely moves)."""
    assert a.keys() == b.keys()
    for k in a:
        tol = max(rel * float(np.ptp(a[k])), 1e-15)
        assert float(np.max(np.abs(a[k] - b[k]))) <= tol, k


@pytest.mark.timeout(300)
def test_the_uncompiled_source_computes_the_same_run(tmp_path):
    """NUMBA_DISABLE_JIT=1 runs the kernels as plain Python (for debugging and coverage): the
    same run to 1e-9 of each column's range (compiled math functions may round differently
    in the last bit; nothing else differs)."""
    plain, _ = _run_subprocess(tmp_path, {"NUMBA_DISABLE_JIT": "1"}, "plain")
    compiled = _flat(run(load_config(CASE[0], CASE[1])).data)
    _assert_same_run(compiled, plain, 1e-9)


@pytest.mark.timeout(300)
def test_the_kernel_cache_lives_outside_the_package_and_is_reused(tmp_path):
    """A fresh cache folder fills on the first run (so a read-only installation still
    caches: nothing is written beside the sources) and the second run adds nothing. The
    first run says on stderr that it compiles, and then how long it took; the second, which
    loads the kernels, says nothing of it."""
    cache = tmp_path / "cache"
    env = {"DUALTELE_CACHE_DIR": str(cache)}
    first, err1 = _run_subprocess(tmp_path, env, "first")
    _assert_compile_notice(err1, cached=True)
    files = sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file())
    assert any(str(f).endswith(".nbi") for f in files) and any(str(f).endswith(".nbc") for f in files)
    assert len({f.parts[0] for f in files}) == 1            # one folder: numba's version
    second, err = _run_subprocess(tmp_path, env, "second")
    assert sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file()) == files
    assert "compile at every start" not in err
    assert "compil" not in err, err
    _assert_same_run(first, second, 0.0)
    # another scheme compiles its laws and the step bound to them, nothing it shares
    direct, err = _run_subprocess(tmp_path, env, "direct", "direct")
    _assert_compile_notice(err, cached=True)
    def base(f):                                 # a kernel's cache files: <module>.<name>-<line>.py311...
        return f.name.split(".py")[0]
    shared = {base(f) for f in files if "__" not in base(f)}
    added = [f for f in cache.rglob("*.nbc") if f.relative_to(cache) not in files]
    assert added and not [f.name for f in added if base(f) in shared]      # no kernel paper's run built rebuilt
    assert any("node_step__" in f.name for f in added) and any(f.name.startswith("direct.") for f in added)
    # both loaded into a third process: each scheme's step its own (compiled in two processes,
    # a step named as another's would be taken for it)
    both, err = _run_subprocess(tmp_path, env, "both", "paper", "direct")
    assert "compil" not in err, err
    _assert_same_run({f"paper:{k}": v for k, v in first.items()} | direct, both, 0.0)


# one kernel and what it calls, not a whole run: without a cache every kernel takes the same
# path (numba.njit(cache=False)), and a run would compile all of them for a minute of CI
HIST = """
from dualtele.network import hist
H, A, G = hist.new_arrays()
hist.hist_add(H, A, 2, 5_000_000)
print(int(H[2].sum()), int(A[2, hist.HS.n]), int(A[2, hist.HS.sum]))
"""


@pytest.mark.timeout(300)
def test_nowhere_to_cache_still_runs_and_says_so(tmp_path):
    p = subprocess.run([sys.executable, "-c", HIST], env={**os.environ, "DUALTELE_CACHE_DIR": "/dev/null/cache"},
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["1", "1", "5000000"]       # the compiled kernel ran
    assert "compile at every start" in p.stderr
    _assert_compile_notice(p.stderr, cached=False)


def _assert_compile_notice(err: str, cached: bool) -> None:
    """One line before the compile (what, about how long, where it is cached) and one after it
    with the seconds, in that order, each once."""
    import re
    lines = err.splitlines()
    start = [i for i, ln in enumerate(lines) if ln.startswith("dualtele: compiling the control kernels")]
    done = [i for i, ln in enumerate(lines) if re.fullmatch(r"dualtele: kernels compiled in \d+\.\d s", ln)]
    assert len(start) == 1 and len(done) == 1 and start[0] < done[0], err
    assert re.search(r"typically \d+-\d+ s", lines[start[0]]) and ("cached in" in lines[start[0]]) == cached, err
    assert float(lines[done[0]].split()[-2]) > 0


def test_pinocchio_dynamics_compute_what_the_closed_form_does():
    """dynamics: pinocchio (Pinocchio called at every evaluation, the fallback for arms the
    closed form does not cover) against the default closed form, on every arm at once."""
    path, sets = CASE
    cfg = load_config(path, [*sets, "timing.duration=0.5"])

    def pinocchio(block, arm):
        return block.model_copy(update={arm: getattr(block, arm).model_copy(update={"dynamics": "pinocchio"})})
    pinned = cfg.model_copy(update={"m1": pinocchio(cfg.m1, "device"), "m2": pinocchio(cfg.m2, "device"),
                                    "slave": pinocchio(cfg.slave, "arm")})
    assert pinned.slave.arm.dynamics == "pinocchio" and cfg.slave.arm.dynamics == "auto"
    _assert_same_run(_flat(run(cfg).data), _flat(run(pinned).data), 1e-9)


def _scaled(x, k):
    return x * k


def test_a_kernel_called_with_constants_is_compiled_once_per_argument_types():
    """numba would type a constant argument as its value and build the callee (with all it
    links in) once per value: the lock-step loop's per-node tick was built three times. The
    kernel decorator types a call from compiled code by the argument types alone."""
    from numba.core import types

    from dualtele.jit import DISABLED, kernel
    require(not DISABLED, "compiled kernels (this run has NUMBA_DISABLE_JIT=1: nothing is typed)", None)
    inner = kernel(_scaled)
    for k in (0, 1, 2):
        _, _, args, _ = inner.get_call_template((types.float64, types.literal(k)), {})
        assert args == (types.float64, types.int64)
    assert [tuple(s) for s in inner.signatures] == [(types.float64, types.int64)]

    @kernel
    def outer(x):
        return inner(x, 0) + inner(x, 1) + inner(x, 2)

    assert outer(2.0) == 6.0
    assert len(inner.signatures) == 1


FINGERPRINT = """
import sys
sys.path.insert(0, sys.argv[1])
from dualtele.jit import closure_fingerprint
import lawmod
print(closure_fingerprint(lawmod.tick.py_func))
"""
LAWMOD = """
from dualtele.jit import kernel
from helpers import GAIN, OFFSETS, scale
@kernel
def tick(x):
    return scale(x[OFFSETS.a]) * GAIN
"""
HELPERS = """
from collections import namedtuple
from dualtele.jit import kernel
OFFSETS = namedtuple("Offsets", "a b")(0, 1)
GAIN = 2.0
@kernel
def scale(v):
    return 3.0 * v
@kernel
def unused(v):
    return v
"""


@pytest.mark.parametrize("edit, changes", [
    (("", ""), False),
    (("GAIN = 2.0", "GAIN = 2.0   # a comment: no code"), False),
    (("    return v\n", "    return v + 1.0\n"), False),           # a kernel the law does not call
    (("    return 3.0 * v", "    return 4.0 * v"), True),           # the callee's code
    (("GAIN = 2.0", "GAIN = 2.5"), True),                             # a constant it reads
    (("(0, 1)", "(1, 0)"), True),                                     # a block's offsets
])
def test_a_kernels_cache_key_follows_its_source_closure(tmp_path, edit, changes):
    """A kernel's key covers what it calls and reads in other files, and nothing else: an
    edit elsewhere in the callee's file, a comment, or a kernel it does not call leaves the
    key (and its compiled code) alone; the callee's code or a constant it reads changes it."""
    def fingerprint(helpers: str) -> str:
        d = tmp_path / f"v{abs(hash(helpers))}"
        d.mkdir(exist_ok=True)
        (d / "lawmod.py").write_text(LAWMOD)
        (d / "helpers.py").write_text(helpers)
        p = subprocess.run([sys.executable, "-c", FINGERPRINT, str(d)], capture_output=True, text=True, timeout=60,
                           env={**os.environ, "DUALTELE_CACHE_DIR": str(tmp_path / "cache")})
        assert p.returncode == 0, p.stderr
        return p.stdout.strip()
    assert (fingerprint(HELPERS) != fingerprint(HELPERS.replace(*edit))) == changes


def test_specialize_binds_a_global_on_every_call_path():
    """The node step, bound to two schemes' laws: each copy (and the copies of the callers on
    the path to the bound names) reads its own laws, under a name of its own; a kernel off the
    path is shared."""
    from dualtele.jit import DISABLED, specialize
    from dualtele.runtime import step
    from dualtele.schemes import registry
    require(not DISABLED, "compiled kernels (this run has NUMBA_DISABLE_JIT=1)", None)
    a = step.for_scheme(step.node_step_at, "paper")
    b = step.for_scheme(step.node_step_at, "direct")
    assert a is step.for_scheme(step.node_step_at, "paper") and a is not b
    ga, gb = a.py_func.__globals__, b.py_func.__globals__
    assert ga["node_step"] is not gb["node_step"] and ga["node_step"] is not step.node_step
    lt = ga["node_step"].py_func.__globals__["law_tick"].py_func.__globals__
    assert lt["MASTER_TICK"] is registry.get("paper").master.tick and lt["SLAVE_TICK"] is registry.get("paper").slave.tick
    assert ga["node_views"] is gb["node_views"] is step.node_views                  # off the path: shared
    assert ga["node_step"].py_func.__globals__["poll"] is step.poll
    assert a.py_func.__qualname__ != b.py_func.__qualname__ and a.py_func.__qualname__.startswith("node_step_at__")
    with pytest.raises(ValueError, match="reads none of"):
        specialize(step.node_views, MASTER_TICK=None)


def test_threads_binding_one_step_get_one_copy_cached_outside_the_package():
    """The batched runner's threads bind the step at once: one copy for all, its cache in
    the kernel cache folder (a race once put one in the sources' __pycache__)."""
    from concurrent.futures import ThreadPoolExecutor

    from dualtele.jit import CACHE_DIR, DISABLED
    from dualtele.runtime import step, system
    require(not DISABLED and CACHE_DIR is not None, "compiled kernels with a cache folder", None)
    with ThreadPoolExecutor(8) as ex:
        got = list(ex.map(lambda _: step.for_scheme(system.run_ticks, "tdpa"), range(16)))
    assert all(g is got[0] for g in got)
    assert Path(got[0]._cache.cache_path).is_relative_to(CACHE_DIR)
