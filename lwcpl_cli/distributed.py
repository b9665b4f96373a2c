"""Where independent tasks run: in this process, in local processes, or on a Dask cluster.

The library maps one function over items (a log, a demonstration, a trial) with
:func:`run_tasks` and never needs to know where the calls run. Three runners:

- :class:`SerialRunner`: in this process, in order (the default of ``ingest`` and
  ``estimate-constraints``);
- :class:`ProcessRunner`: a spawned ``ProcessPoolExecutor`` with one BLAS thread per worker
  (``benchmark --jobs N``);
- :class:`DaskRunner`: a ``dask.distributed`` cluster (``--dask ADDRESS|local[:N]``), from a
  laptop's ``LocalCluster`` to SLURM through dask-jobqueue.

Guarantees, whatever the runner and the number of workers:

- **Same results.** Results come back in item order and each task depends on its item
  only; on a worker a task runs with one BLAS thread (as ``--jobs`` always did), so the
  client writes the same artifact bit for bit.
- **Failures isolated.** A task that raises an lwcpl error (bad input) comes back as a
  :class:`TaskError` value, reported like any bad input; the other tasks go on. With
  ``stop_on_error`` the error of the first failing item (in item order, as a serial run
  would raise it) is raised once the items before it are done; later tasks are cancelled.
- **Retries.** On Dask, a task (a batch of up to a few short items, see :func:`batch_sizes`) that
  raises anything else (a bug, a transient I/O error) is re-run whole up to :data:`RETRIES` times; a task whose worker dies (killed, out of memory) is
  rescheduled on another worker up to :data:`ALLOWED_FAILURES` times by the scheduler, then
  reported as a failed item (:class:`WorkerLost`), never a hang.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import itertools
import logging
import os
import pickle
import queue
import time
import uuid
import warnings
from collections.abc import Callable, Generator, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from lwcpl_cli.errors import EXIT_USAGE, InputNotFound, LwcplError, UsageError

RETRIES = 2  # Dask: re-runs of a task that raised something other than an lwcpl error
ALLOWED_FAILURES = 3  # Dask: reschedules of a task whose worker died, before it counts as failed
CONNECT_TIMEOUT_S = 10
POLL_S = 0.25  # how often the progress counts are refreshed (and the scheduler asked what runs) on Dask
INSTALL_HINT = "pip install 'lwcpl[dask]'"


@dataclass
class Counts:
    """Progress of one :func:`run_tasks` call."""

    total: int
    done: int = 0
    failed: int = 0
    running: int = 0


Progress = Callable[[str, Counts], None]  # (label, counts)


@dataclass
class TaskError:
    """The outcome of a task that failed with an lwcpl error (instead of its value)."""

    error: LwcplError


class WorkerLost(LwcplError):
    """A task's worker died more often than the scheduler allows (killed, out of memory)."""

    exit_code = EXIT_USAGE


class Runner:
    """Runs ``fn(item)`` for every item; subclasses decide where."""

    workers: int = 1
    progress: Progress | None = None

    def outcomes(self, fn: Callable[[Any], Any], items: Sequence[Any], label: str,
                 blas_threads: int | None = None, batch: bool = False) -> Generator[tuple[int, Any], None, None]:
        """(index, value or TaskError) in completion order; closing the generator cancels the rest."""
        raise NotImplementedError

    def _report(self, label: str, counts: Counts) -> None:
        if self.progress is not None:
            self.progress(label, counts)


def run_tasks(fn: Callable[[Any], Any], items: Sequence[Any], runner: Runner | None = None, *,
              label: str = "tasks", stop_on_error: bool = False, blas_threads: int | None = None,
              batch: bool = False) -> list[Any]:
    """``[fn(item) for item in items]`` on ``runner`` (default: serial, in this process).

    A task that fails with an lwcpl error gives a :class:`TaskError` in its place, or, with
    ``stop_on_error``, the error of the first failing item is raised. ``blas_threads``: BLAS
    threads of a task on a Dask worker (default: as many as this process has, so that BLAS
    sums in the order of a serial run here; :class:`ProcessRunner` always uses one).
    ``batch``: the calls are short (a log, a demonstration: tens of ms), so that a Dask task
    may run several items one after the other (:func:`batch_sizes`); each item's outcome is
    still its own.
    """
    runner = runner or SerialRunner()
    items = list(items)
    results: list[Any] = [_MISSING] * len(items)
    first_bad: int | None = None
    gen = runner.outcomes(fn, items, label, blas_threads, batch)
    try:
        for i, out in gen:
            results[i] = out
            if stop_on_error and isinstance(out, TaskError) and (first_bad is None or i < first_bad):
                first_bad = i
            # an earlier item may still fail: wait for those, not for the later ones
            if first_bad is not None and all(results[j] is not _MISSING for j in range(first_bad)):
                break
    finally:
        gen.close()  # cancels what is still pending
    if first_bad is not None:
        raise results[first_bad].error
    return results


_MISSING = object()


def _outcome(fn: Callable[[Any], Any], item: Any) -> Any:
    try:
        return fn(item)
    except LwcplError as exc:
        return TaskError(exc)


class SerialRunner(Runner):
    """In this process, in item order (exceptions other than lwcpl errors propagate)."""

    def __init__(self, progress: Progress | None = None) -> None:
        self.progress = progress

    def outcomes(self, fn: Callable[[Any], Any], items: Sequence[Any], label: str,
                 blas_threads: int | None = None, batch: bool = False) -> Generator[tuple[int, Any], None, None]:
        counts = Counts(len(items))
        for i, item in enumerate(items):
            counts.running = 1
            self._report(label, counts)
            out = _outcome(fn, item)
            counts.running = 0
            counts.failed += isinstance(out, TaskError)
            counts.done += not isinstance(out, TaskError)
            self._report(label, counts)
            yield i, out


def _init_process_worker() -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def outcome(fn: Callable[[Any], Any], item: Any) -> Any:
    """``fn(item)``, or a :class:`TaskError` whose error survives pickling to the client when it
    raises an lwcpl error: what a worker returns, also for a task that runs several steps and
    reports each one's failure on its own."""
    out = _outcome(fn, item)
    if isinstance(out, TaskError):
        out = TaskError(_portable(out.error))
    return out


def _portable(exc: LwcplError) -> LwcplError:
    """``exc`` if it pickles back to itself, else a plain LwcplError with its message and exit code."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # an error class whose __init__ takes other arguments than its message
        plain = LwcplError(exc.message, path=exc.path, params=exc.params)
        plain.exit_code = exc.exit_code
        return plain


class ProcessRunner(Runner):
    """A spawned ProcessPoolExecutor, one BLAS thread per process even for one worker: the same
    floating-point summation order whatever the number, so results are bit-identical across it
    (and N processes on N cores never oversubscribe)."""

    def __init__(self, workers: int, progress: Progress | None = None) -> None:
        self.workers = workers
        self.progress = progress

    def outcomes(self, fn: Callable[[Any], Any], items: Sequence[Any], label: str,
                 blas_threads: int | None = None, batch: bool = False) -> Generator[tuple[int, Any], None, None]:
        counts = Counts(len(items))
        os.environ["OPENBLAS_NUM_THREADS"] = "1"  # inherited by the spawned workers
        with ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                 initializer=_init_process_worker) as pool:
            pending = {pool.submit(outcome, fn, item): i for i, item in enumerate(items)}
            try:
                while pending:
                    counts.running = min(len(pending), self.workers)
                    self._report(label, counts)
                    done, _ = wait_futures(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        out = f.result()
                        counts.failed += isinstance(out, TaskError)
                        counts.done += not isinstance(out, TaskError)
                        yield pending.pop(f), out
                counts.running = 0
                self._report(label, counts)
            finally:
                for f in pending:
                    f.cancel()


def parse_dask(spec: str) -> tuple[str, int | None]:
    """``local`` / ``local:N`` → ("local", N or None: one worker per core); else (address, None)."""
    spec = spec.strip()
    if spec == "local" or spec.startswith("local:"):
        n = spec.partition(":")[2]
        if not n:
            return "local", None
        if not n.isdigit() or int(n) < 1:
            raise UsageError(f"--dask {spec!r}: expected local, local:N with N >= 1 workers, or a scheduler address")
        return "local", int(n)
    if not spec:
        raise UsageError("--dask needs local, local:N or a scheduler address (tcp://host:8786)")
    return spec, None


def _require_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise UsageError(f"--dask needs dask.distributed, which is not installed: {INSTALL_HINT}") from None
    return distributed


# Dask settings of the clusters lwcpl starts itself (``local:N``), never of a scheduler it is
# pointed at. Nothing reads what these monitors collect without a dashboard, and on 2 cores
# their upkeep is taken from the tasks (measured: an idle local:2 cluster, client and workers,
# used 6.5-7.4 % of a core with Dask's defaults, 1.5-1.6 % with these):
LOCAL_CONFIG: dict[str, Any] = {
    # the statistical profiler (a stack sample of every thread every 10 ms)
    "distributed.worker.profile.enabled": False,
    # the event loop's health tick, 50 a second in the scheduler, each nanny and each worker:
    # a loop blocked longer than distributed.admin.tick.limit (3 s) is still logged
    "distributed.admin.tick.interval": "1s",
    # the CPU, memory, network and disk sample of every server (for the dashboard), 2 a second
    "distributed.admin.system-monitor.interval": "5s",
    # the memory limits' check (spill, pause, and the nanny's terminate at 95 %), 10 a second in
    # each worker and nanny; twice a second still stops a worker long before a fleet task's
    # results (≈1 MB a log) fill its memory
    "distributed.worker.memory.monitor-interval": "500ms",
    # Dask's MALLOC_TRIM_THRESHOLD_=65536 makes glibc mmap and unmap every large numpy
    # temporary; it cost the benchmark's trials 7-10 % of their time (16 trials: 40.2 / 40.9 s
    # with it, 38.2 / 36.0 s without, --jobs 2 36.4 / 36.3 s, alternating runs, idle machine)
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}


def local_cluster(workers: int | None = None) -> Any:
    """A LocalCluster of ``workers`` single-threaded worker processes (default: one per core).

    Processes, not threads: each task gets its own interpreter and BLAS (results as on a
    remote worker), a worker can die without taking the client with it, and pure-Python
    parts of ingest run in parallel despite the GIL.
    """
    distributed = _require_distributed()
    import dask

    # the scheduler reads these when it starts (in this process for a LocalCluster), the workers
    # when the nannies spawn them (LOCAL_CONFIG says why each one).
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES, **LOCAL_CONFIG}):
        return distributed.LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)


@contextlib.contextmanager
def dask_runner(spec: str, progress: Progress | None = None) -> Iterator[DaskRunner]:
    """The runner of ``--dask spec``: a LocalCluster started (and stopped) here, or a running scheduler."""
    distributed = _require_distributed()
    address, workers = parse_dask(spec)
    with contextlib.ExitStack() as stack:
        if address == "local":
            cluster = stack.enter_context(local_cluster(workers))
            target: Any = cluster
        else:
            target = address
        try:
            client = distributed.Client(target, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"--dask {spec}: cannot reach a Dask scheduler there ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())}); start one with `dask scheduler`") from None
        stack.enter_context(client)
        if not client.nthreads():
            warnings.warn(f"the Dask scheduler at {address} has no workers yet: the tasks wait for them", stacklevel=3)
        yield DaskRunner(client, progress)


def blas_limits() -> dict[str, int]:
    """This process's BLAS thread counts, by library (threadpoolctl prefix)."""
    from threadpoolctl import threadpool_info

    return {i["prefix"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


@functools.lru_cache(maxsize=1)
def _worker_blas() -> Any:
    """This worker process's BLAS controller, built once: ``threadpool_limits`` rescans the
    loaded libraries at every call (1.1 ms a task with pinocchio loaded, measured), the
    controller's ``limit`` does not (0.02 ms). scipy's BLAS is loaded first so that it is seen."""
    from lwcpl_cli.blas import ThreadpoolController  # imports scipy.linalg, as the estimate does

    return ThreadpoolController()


def _on_worker(fn: Callable[[Any], Any], items: Sequence[Any], blas: int | dict[str, int]) -> list[Any]:
    """The task as it runs on a Dask worker, one outcome per item: with the client's BLAS
    threads (a sum over threads is ordered by their number: a dot product differs in the last
    bit between 1 and 2), errors made portable, and a path the worker cannot see named with
    the worker and the reason."""
    with _worker_blas().limit(limits=blas, user_api="blas" if isinstance(blas, int) else None):
        return [_worker_outcome(fn, item) for item in items]


def _worker_outcome(fn: Callable[[Any], Any], item: Any) -> Any:
    out = outcome(fn, item)
    if isinstance(out, TaskError) and isinstance(out.error, InputNotFound):
        from distributed import get_worker

        err = out.error
        out = TaskError(_portable(err.reworded(
            f"{err.message} (on Dask worker {get_worker().address}: workers open the inputs by path, "
            "so they must see the client's files at the same path, e.g. on a shared filesystem)")))
    return out


MAX_BATCH = 4  # items of one Dask task at most (run_tasks(batch=True))
TASKS_PER_WORKER = 4  # a batch is at most 1 / TASKS_PER_WORKER of what is left per worker


def batch_sizes(n: int, workers: int) -> list[int]:
    """How many items each Dask task of a ``batch`` call runs, in item order.

    A task costs the client, the scheduler and the worker ≈3.5 ms of CPU whatever it does
    (no-op tasks on local:2), and a task's result is sent in one message: a few items per task
    save most of that on items of ≈100 ms. The sizes shrink towards the end (as guided
    self-scheduling does) so that every worker stays busy until the last items: a batch is at
    most what is left divided by ``workers * TASKS_PER_WORKER``, and at most MAX_BATCH.
    """
    sizes, left = [], n
    while left:
        size = max(1, min(MAX_BATCH, left // (workers * TASKS_PER_WORKER)))
        sizes.append(size)
        left -= size
    return sizes


class DaskRunner(Runner):
    """Tasks on a dask.distributed cluster: one future per item (or per batch of items),
    results gathered by the client."""

    def __init__(self, client: Any, progress: Progress | None = None) -> None:
        self.client = client
        self.progress = progress

    @property
    def workers(self) -> int:  # type: ignore[override]
        return max(1, sum(self.client.nthreads().values()))

    def outcomes(self, fn: Callable[[Any], Any], items: Sequence[Any], label: str,
                 blas_threads: int | None = None, batch: bool = False) -> Generator[tuple[int, Any], None, None]:
        from distributed.scheduler import KilledWorker

        counts = Counts(len(items))
        blas = blas_threads or blas_limits()
        token = uuid.uuid4().hex[:8]
        ends = list(itertools.accumulate(batch_sizes(len(items), self.workers) if batch else [1] * len(items)))
        chunks = [range(start, end) for start, end in zip([0, *ends], ends, strict=False)]
        task = functools.partial(_on_worker, fn, blas=blas)
        # one map: one graph update for the scheduler, not one message a task
        futures = self.client.map(task, [[items[i] for i in c] for c in chunks], pure=False, retries=RETRIES,
                                  key=[f"lwcpl-{label}-{token}-{c.start}" for c in chunks])
        pending = dict(zip(futures, chunks, strict=True))
        # finished futures arrive through their done callbacks: O(1) a task, where a wait() over
        # the pending ones cost O(pending) each time (3.0 against 2.1 ms of client CPU a task)
        finished: queue.SimpleQueue[Any] = queue.SimpleQueue()
        for f in futures:
            f.add_done_callback(finished.put)
        # the items of a batch whose worker died too often, rerun one task at a time, so that only the
        # item that kills its worker fails (and not the items of a task beside it on that worker)
        alone: collections.deque[int] = collections.deque()

        def next_alone() -> None:
            if alone:
                i = alone.popleft()
                f = self.client.submit(task, [items[i]], pure=False, retries=RETRIES, key=f"lwcpl-{label}-{token}-{i}-alone")
                pending[f] = range(i, i + 1)
                f.add_done_callback(finished.put)

        poll = POLL_S if self.progress is not None else 1.0  # without progress: wake for results (and Ctrl-C)
        asked = -POLL_S
        try:
            while pending:
                # what runs is a question to the scheduler: asked at most every POLL_S, not at every result
                if self.progress is not None and time.monotonic() - asked >= POLL_S:
                    counts.running, asked = self._running(pending), time.monotonic()
                counts.running = min(counts.running, len(pending))
                self._report(label, counts)
                try:
                    done = [finished.get(timeout=poll)]
                except queue.Empty:  # nothing finished yet: refresh the counts
                    continue
                while not finished.empty():
                    done.append(finished.get())
                for f in done:
                    if f not in pending:
                        continue
                    chunk = pending.pop(f)
                    if str(f.key).endswith("-alone"):
                        next_alone()
                    try:
                        outs = f.result()
                    except KilledWorker as exc:
                        if len(chunk) > 1:  # which item killed its worker? Each one alone: only that one fails
                            alone.extend(chunk)
                            if not any(str(g.key).endswith("-alone") for g in pending):
                                next_alone()
                            continue
                        outs = [TaskError(WorkerLost(
                            f"{label} task {i}: its worker died {ALLOWED_FAILURES + 1} times ({exc}); "
                            "the worker was killed or ran out of memory")) for i in chunk]
                    for i, out in zip(chunk, outs, strict=True):
                        counts.failed += isinstance(out, TaskError)
                        counts.done += not isinstance(out, TaskError)
                        yield i, out
            counts.running = 0
            self._report(label, counts)
        finally:
            if pending:
                self.client.cancel(list(pending))

    def _running(self, pending: dict[Any, range]) -> int:
        keys = {f.key for f in pending}
        busy = sum(1 for on_worker in self.client.processing().values() for k in on_worker if k in keys)
        return min(busy, self.workers)
