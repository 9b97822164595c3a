"""Where a sweep's points run. The sweep hands a backend a list of points and receives each
point's CSV row (or the exception it raised) as it finishes; resuming, the progress bar and
the CSV stay in :class:`dualtele.analysis.sweep.Sweep`, the same for every backend.

* :class:`Batched` (the default): the batched lock-step runner (:mod:`dualtele.batch`) steps
  many points' runs together in one compiled loop on this process's threads, one per core;
  the points it does not cover (:func:`dualtele.batch.pack.unsupported`: Pinocchio or filterpy
  per tick, a non-default block) run on a :class:`ProcessPool` after it. No server is started.
* :class:`ProcessPool` (``--backend processes``): a ``spawn`` process pool on this machine, one
  worker per core, each point run by run with the single-run lock-step runner.
* :class:`DaskCluster` (``--cluster tcp://scheduler:8786``): the points go to a running Dask
  distributed scheduler and its workers, on as many machines as it has. Dask was chosen over
  Ray because it is pure Python, installs from PyPI in seconds with no native runtime, its
  futures API is the ``concurrent.futures`` one the local backend already uses, and a local
  cluster runs inside a test process (``LocalCluster(processes=False)``); Ray brings a large
  native runtime and its own object store, none of which a sweep of independent, small jobs
  needs.

Every backend implements ``run(tasks)``; :class:`Batched` drives
:class:`dualtele.analysis.points.PointJob` objects itself, so the ragged run lengths of the
free response (an undecided point asks for a longer run) join the next call's batch.
"""

from __future__ import annotations

import os
import uuid
from collections import deque
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from multiprocessing import get_context
from typing import Protocol

from dualtele.analysis.grid import SweepError
from dualtele.analysis.spawn import one_thread_children
from dualtele.analysis.points import PointJob, PointTask, analytic_point, evaluate

Outcome = tuple[PointTask, "dict | BaseException"]


class Backend(Protocol):
    name: str
    workers: int

    def run(self, tasks: list[PointTask]) -> Iterator[Outcome]:
        """Yield (task, row) or (task, exception) as each point finishes, in any order."""

    def close(self, cancel: bool = False) -> None:
        """Release everything started; cancel=True drops points not yet finished."""




class ProcessPool:
    name = "processes"

    def __init__(self, workers: int | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)
        self._ex: ProcessPoolExecutor | None = None

    def run(self, tasks: list[PointTask]) -> Iterator[Outcome]:
        if not tasks:
            return
        self.workers = min(self.workers, len(tasks))
        with one_thread_children():             # (every worker is spawned by these submits)
            self._ex = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"))
            pending = {self._ex.submit(evaluate, t): t for t in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fu in done:
                task = pending.pop(fu)
                try:
                    yield task, fu.result()
                except Exception as e:          # a point that crashed is not "done": retried on resume
                    yield task, e

    def close(self, cancel: bool = False) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=not cancel, cancel_futures=cancel)
            self._ex = None


class DaskCluster:
    name = "dask"

    def __init__(self, address: str, connect_timeout: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise SweepError("--cluster needs Dask distributed: pip install 'dualtele[cluster]'") from None
        try:
            self.client = Client(address, timeout=connect_timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError(f"--cluster {address}: cannot reach a Dask scheduler there ({e}); start one with "
                             "`dask scheduler` and workers with `dask worker {address}` (docs/stability.md)") from None
        self.address = address
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._futures: dict = {}

    def run(self, tasks: list[PointTask]) -> Iterator[Outcome]:
        from distributed import as_completed
        if not tasks:
            return
        if not self.client.nthreads():
            raise SweepError(f"--cluster {self.address}: the scheduler has no workers")
        run_id = uuid.uuid4().hex[:12]
        self._futures = {self.client.submit(evaluate, t, pure=False, key=f"dualtele-point-{run_id}-{i}"): t
                         for i, t in enumerate(tasks)}
        for fu in as_completed(list(self._futures), loop=self.client.loop):
            task = self._futures.pop(fu)
            try:
                yield task, fu.result()
            except Exception as e:
                yield task, e
            finally:
                fu.release()

    def close(self, cancel: bool = False) -> None:
        if self._futures:
            self.client.cancel(list(self._futures))
            self._futures = {}
        self.client.close()


class Batched:
    """Points' runs stepped together by the batched runner, in chunks: while one chunk's
    compiled loop runs (on numba's threads, without the interpreter lock), this thread judges
    the previous chunk's results and packs the next. A chunk takes the pending runs of the
    points in progress (an undecided free response asks for a longer run: run lengths are
    ragged) plus new points, up to `chunk_points` new points, `max_ticks` ticks and
    `max_rows` recorded rows (memory ~1.3 kB a row; a chunk is not interruptible, ~2 s on
    two cores). Free-response runs record only the columns the verdict reads. A process pool
    beside the batch takes the points it does not cover, whole, as soon as they are met, and,
    in a sweep of at least `POOL_ANALYSES` points, the analyses of the others (``--analytic``;
    fewer are analysed in this process, where no pool has to be started for them)."""
    name = "batch"
    POOL_ANALYSES = 8

    def __init__(self, workers: int | None = None, chunk_points: int | None = None, max_ticks: int = 1_000_000,
                 max_rows: int = 250_000):
        from dualtele.batch.runner import threads
        self.workers = threads(workers)
        self.chunk_points, self.max_ticks, self.max_rows = chunk_points, max_ticks, max_rows
        self._pool_workers = max(1, workers or os.cpu_count() or 1)
        self._pool: ProcessPoolExecutor | None = None
        self._singles: dict = {}                          # future -> task, on the process pool
        self._analyses: dict = {}                         # id(job) -> future of its analysis columns
        self._waiting: list = []                          # jobs done but for their analyses

    def run(self, tasks: list[PointTask]) -> Iterator[Outcome]:
        from dualtele.analysis.freeresponse import judged_columns
        from dualtele.batch.pack import pack
        from dualtele.batch.runner import execute
        per_chunk = self.chunk_points or min(32, max(2, -(-len(tasks) // 4)))     # >= 4 chunks to overlap
        self._pool_analyses = len(tasks) >= self.POOL_ANALYSES
        self._queue, self._ready = deque(tasks), []
        free_cols = {n: judged_columns(n) for n in ("m1", "m2", "slave")}
        flight = None                                     # (future, runs, packed)
        with ThreadPoolExecutor(1, thread_name_prefix="dualtele-batch") as ex:
            while True:
                runs = yield from self._collect(per_chunk)
                pk = None
                if runs:
                    try:
                        pk = pack([c for _, _, c in runs], [free_cols if tag == "free" else None for _, tag, _ in runs])
                    except Exception as e:                # a run the batch cannot pack: its points fail
                        yield from self._fail(runs, e)
                        runs = []
                if flight is not None:
                    done, flight = flight, None
                    if pk is not None:
                        flight = (ex.submit(execute, pk, self.workers), runs, pk)
                    yield from self._finish(*done)
                elif pk is not None:
                    flight = (ex.submit(execute, pk, self.workers), runs, pk)
                elif not self._ready and not self._queue:
                    break
                yield from self._singles_done(block=False)
                yield from self._analysed(block=False)
        yield from self._analysed(block=True)
        yield from self._singles_done(block=True)

    def _collect(self, per_chunk: int):
        """The next chunk's runs: every pending run of the points fed since the last chunk,
        then new points' runs within the budgets (a point the batch does not cover is set
        aside for the process pool; one that cannot even be built fails here)."""
        from dualtele.batch.pack import unsupported
        runs = [(job, tag, cfg) for job, todo in self._ready for tag, cfg in todo]
        self._ready = []
        ticks = sum(c.timing.n_ticks for _, _, c in runs)
        rows = sum(c.timing.n_ticks // c.output.decimate for _, _, c in runs)
        new = 0
        while self._queue and new < per_chunk and ticks < self.max_ticks and rows < self.max_rows:
            task = self._queue.popleft()
            try:
                job = PointJob(task)
                todo = job.pending()
            except Exception as e:
                yield task, e
                continue
            if unsupported(job.cfg) is not None:
                self._singles[self._submit(evaluate, task)] = task
                continue
            if task.analytic and self._pool_analyses:
                self._analyses[id(job)] = self._submit(analytic_point, task)
            new += 1
            runs += [(job, tag, cfg) for tag, cfg in todo]
            ticks += sum(c.timing.n_ticks for _, c in todo)
            rows += sum(c.timing.n_ticks // c.output.decimate for _, c in todo)
        return runs

    def _finish(self, future, runs, pk):
        """Feed a finished chunk's results to their points; yield the points that are done."""
        from dualtele.batch.runner import results
        try:
            future.result()
            res = results(pk, [tag == "scenario" for _, tag, _ in runs])
        except Exception as e:
            yield from self._fail(runs, e)
            return
        failed: dict = {}
        for (job, tag, _), r in zip(runs, res):
            if id(job) not in failed:
                try:
                    job.feed(tag, r)
                except Exception as e:
                    failed[id(job)] = e
        for job in {id(j): j for j, _, _ in runs}.values():
            try:
                if id(job) in failed:
                    raise failed[id(job)]
                todo = job.pending()
                if todo:
                    self._ready.append((job, todo))
                elif id(job) in self._analyses:
                    self._waiting.append(job)
                else:
                    yield job.task, job.row()
            except Exception as e:
                self._analyses.pop(id(job), None)
                yield job.task, e

    def _analysed(self, block: bool) -> Iterator[Outcome]:
        """The rows of simulated points whose analyses have come back."""
        still = []
        for job in self._waiting:
            fu = self._analyses[id(job)]
            if block or fu.done():
                del self._analyses[id(job)]
                try:
                    yield job.task, job.row(analytic=fu.result())
                except Exception as e:
                    yield job.task, e
            else:
                still.append(job)
        self._waiting = still

    @staticmethod
    def _fail(runs, e):
        for job in {id(j): j for j, _, _ in runs}.values():
            yield job.task, e

    def _submit(self, fn, task: PointTask):
        with one_thread_children():             # (a submit may spawn a worker)
            if self._pool is None:
                self._pool = ProcessPoolExecutor(max_workers=self._pool_workers, mp_context=get_context("spawn"))
            return self._pool.submit(fn, task)

    def _singles_done(self, block: bool) -> Iterator[Outcome]:
        while self._singles:
            done, _ = wait(self._singles, timeout=None if block else 0, return_when=FIRST_COMPLETED)
            if not done:
                return
            for fu in done:
                task = self._singles.pop(fu)
                try:
                    yield task, fu.result()
                except Exception as e:
                    yield task, e

    def close(self, cancel: bool = False) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self._pool = None
        self._singles, self._analyses, self._waiting = {}, {}, []


def make_backend(cluster: str | None, workers: int | None, kind: str = "batch") -> Backend:
    if cluster is None:
        return Batched(workers) if kind == "batch" else ProcessPool(workers)
    if workers is not None:
        raise SweepError("--workers is for the local process pool; a cluster's workers are its own")
    return DaskCluster(cluster)
