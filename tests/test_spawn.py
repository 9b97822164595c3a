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
