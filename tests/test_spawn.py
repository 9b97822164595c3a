"""A sweep's workers run their numerical libraries on one thread each."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from dualtele.analysis.spawn import ONE_THREAD, one_thread_children


def _threads_after_numpy() -> tuple[str | None, int]:
    import numpy as np
    np.dot(np.ones((64, 64)), np.ones((64, 64)))          # OpenBLAS has started its pool
    return os.environ.get("OPENBLAS_NUM_THREADS"), len(os.listdir("/proc/self/task"))


def test_workers_spawned_in_the_scope_inherit_one_thread_and_the_parent_is_restored(monkeypatch):
    for k in ONE_THREAD:
        monkeypatch.delenv(k, raising=False)
    with one_thread_children():
        ex = ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn"))
        fu = ex.submit(_threads_after_numpy)
    try:
        env, n = fu.result(timeout=120)
    finally:
        ex.shutdown()
    assert env == "1"
    assert n == 1                       # the worker's main thread alone: no BLAS threads beside it
    assert all(k not in os.environ for k in ONE_THREAD)


def test_a_value_the_user_set_is_kept(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    with one_thread_children():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "3"
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"


def test_the_command_runs_openblas_on_one_thread_unless_the_user_chose(tmp_path):
    import subprocess
    import sys
    code = ("import os\nfrom dualtele.entry import one_blas_thread\none_blas_thread()\n"
            "import numpy as np\nnp.dot(np.ones((256, 256)), np.ones((256, 256)))\n"
            "print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')))")
    env = {k: v for k, v in os.environ.items() if k not in ONE_THREAD}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["1", "1"], out.stderr
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.stdout.split()[0] == "2", out.stderr
