"""The environment a sweep's or a comparison's worker processes are spawned with."""

from __future__ import annotations

import os
from contextlib import contextmanager

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@contextmanager
def one_thread_children():
    """A worker's numerical libraries on one thread each (a worker is one core's share): the
    variables are in the environment while workers are spawned, which they inherit. Set in
    the worker itself they came too late: spawning imports the parent's main module (the CLI:
    numpy, so OpenBLAS has started its threads) before any initializer runs, and each run kept
    a second OpenBLAS thread busy beside it. A value the user set is kept."""
    saved = {k: os.environ.get(k) for k in ONE_THREAD}
    for k, v in ONE_THREAD.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
