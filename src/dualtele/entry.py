"""The `dualtele` command's entry point: signal handlers first (dualtele/early.py), one BLAS
thread, then the heavy imports."""

from __future__ import annotations

import os
import sys

from dualtele.early import hold_signals, quit_if_interrupted


def one_blas_thread(environ=os.environ) -> None:
    """OpenBLAS on one thread unless the user chose otherwise (`OPENBLAS_NUM_THREADS`), set
    before numpy loads it. The command's loops (a node, the lock-step runner, a sweep's runs)
    call BLAS on small arrays now and then, after which OpenBLAS's idle threads spin for a
    while beside the loop: 37% of a batched sweep's CPU samples were `blas_thread_server`
    (perf), and the 12-point grid ran 17-20% faster on one thread at load 3.2-3.7; in three
    node processes on one host a spinning thread takes a core from the others."""
    environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> None:
    hold_signals()
    one_blas_thread()
    from dualtele.cli import main as cli_main        # the heavy imports, once the handlers are in place
    quit_if_interrupted()
    sys.exit(cli_main())
