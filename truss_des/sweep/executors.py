"""Where runs are computed: in this process, in a local process pool, or on a Dask cluster.

All three have one shape — give them a function and tasks, get ``(task, outcome)`` pairs back in the
order runs *finish* — so the sweep logic (:mod:`truss_des.sweep.sweep`) does not know which one it
uses. Scheduling, queues and transport are the standard library's ``concurrent.futures`` or Dask
distributed's; there is no scheduler or socket protocol of our own.

A worker that dies (OOM killer, ``kill -9``, a lost machine) is reported as :class:`WorkerLost` for
the runs it may have held; the sweep resubmits those once. Dask already reschedules a dead worker's
task itself (``distributed.scheduler.allowed-failures``), so there it surfaces only when Dask gives up.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import resource_tracker
from typing import Any

from truss_des.config import ConfigError
from truss_des.stopping import StopSignalMask
from truss_des.sweep.worker import RunTask, init_worker

EXECUTORS = ("local", "process", "dask")


class WorkerLost(RuntimeError):
    """The process computing a run disappeared before returning it; the run may be redone."""


class WorkersCannotStart(ConfigError):
    """The sweep's worker processes die as they start, before any run: nothing is computed or stored."""


def _started() -> bool:
    """The probe a fresh pool runs first: it returns only once a worker has started and imported us."""
    return True


def _cannot_start(error: BaseException) -> WorkersCannotStart:
    main = sys.modules.get("__main__")
    script = getattr(main, "__file__", None)
    advice = (f"each worker starts a fresh Python that imports the script {os.path.basename(script)} again "
              "('spawn'), so a script calling run_sweep must do it under `if __name__ == \"__main__\":` "
              "(https://docs.python.org/3/library/multiprocessing.html#the-spawn-and-forkserver-start-methods)"
              if script else "see the workers' messages on stderr")
    return WorkersCannotStart(f"the sweep's worker processes died while starting ({error}); {advice}; "
                              "nothing was computed or stored. executor='local' runs in this process")


def check_workers(workers: object) -> int:
    """Validate ``--workers`` (1..1024), or raise :class:`ConfigError` before anything starts."""
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise ConfigError(f"--workers: must be a whole number 1..1024 (got {workers!r})")
    return workers


def default_workers() -> int:
    return os.cpu_count() or 1


class LocalExecutor:
    """Runs one after the other in this process: for tests, debugging and profiling."""

    name = "local"
    workers = 1
    abort_stops_runs = True  # a run is in this process: the interruption unwinds it

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def map(self, fn: Callable[[RunTask], Any], tasks: Iterable[RunTask]) -> Iterator[tuple[RunTask, Any]]:
        for task in tasks:
            yield task, fn(task)

    def abort(self) -> None:
        pass


class ProcessExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` fresh processes (``spawn``).

    ``spawn`` rather than ``fork``: the sweep process holds an open SQLite connection, and SQLite's
    documentation forbids carrying one across ``fork`` (a child closing its copy can drop the
    parent's locks). Start-up costs a fraction of a second per worker, once per sweep.
    """

    name = "process"
    abort_stops_runs = True  # abort() stops every worker, and waits for them, before it returns

    def __init__(self, workers: int) -> None:
        self.workers = check_workers(workers)
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> ProcessExecutor:
        context = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=init_worker)
        try:  # a worker that cannot start breaks the pool: say why now, not with every run 'failed'
            self._submit(_started).result()
        except BrokenProcessPool as exc:
            self.__exit__()
            raise _cannot_start(exc) from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        """``submit``, with SIGINT and SIGTERM blocked in this thread meanwhile.

        The pool starts a worker inside ``submit`` when it needs one, and a child inherits the blocked
        mask through ``exec``: a Ctrl-C to the process group that lands while the worker is still
        starting (importing, before its initializer ignores SIGINT) then waits, and is discarded when
        the initializer ignores it (:meth:`WorkerStopper.install`), instead of killing the worker with a
        traceback from ``multiprocessing``'s start-up. The sweep process loses nothing: a signal that
        comes meanwhile goes to another of its threads (the main thread's handler runs it) or waits
        for the unblock."""
        assert self._pool is not None, "use the executor as a context manager"
        # multiprocessing (re)starts its resource tracker on a worker's launch if it is not running, and
        # unblocks the stop signals after: start it first, so that the rest of the submit stays blocked
        resource_tracker.ensure_running()
        with StopSignalMask():
            return self._pool.submit(fn, *args)

    def map(self, fn: Callable[[RunTask], Any], tasks: Iterable[RunTask]) -> Iterator[tuple[RunTask, Any]]:
        assert self._pool is not None, "use the executor as a context manager"
        futures: dict[Future, RunTask] = {}
        broken = False
        for task in tasks:
            try:
                futures[self._submit(fn, task)] = task
            except BrokenProcessPool:
                broken = True
                yield task, WorkerLost("the process pool broke before this run started")
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                error = future.exception()
                if isinstance(error, BrokenProcessPool):
                    broken = True
                    yield futures[future], WorkerLost(f"a worker process died: {error}")
                else:
                    yield futures[future], error if error is not None else future.result()
        if broken:  # a broken pool takes no new work: start a fresh one for a retry round
            self.__exit__()
            self.__enter__()

    def abort(self) -> None:
        """Stop now: SIGTERM every worker (runs are marked interrupted), SIGKILL those that linger."""
        pool = self._pool
        if pool is None:
            return
        processes = list(getattr(pool, "_processes", {}).values())  # no public API before Python 3.14
        for process in processes:
            with contextlib.suppress(ProcessLookupError):  # it may exit between the check and the signal
                if process.is_alive():
                    os.kill(process.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
        pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None


class DaskExecutor:
    """Runs on an existing Dask distributed cluster (``--scheduler tcp://host:8786``).

    Each run is one task keyed by its run key, so two sweep processes submitting the same run share
    one computation. Workers need ``truss-des`` installed at the same version as the sweep process.
    """

    name = "dask"
    abort_stops_runs = False  # abort() only cancels what has not started; a running task finishes

    def __init__(self, scheduler: str) -> None:
        if not scheduler:
            raise ConfigError(DASK_NEEDS_SCHEDULER)
        self.scheduler = scheduler
        self._client = None
        self.workers = 0

    def __enter__(self) -> DaskExecutor:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--executor dask needs Dask distributed: pip install -e '.[dask]'") from None
        try:
            self._client = Client(self.scheduler, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler: cannot reach the Dask scheduler at {self.scheduler}: {exc}") from None
        self.workers = len(self._client.scheduler_info().get("workers", {}))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def map(self, fn: Callable[[RunTask], Any], tasks: Iterable[RunTask]) -> Iterator[tuple[RunTask, Any]]:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        client = self._client
        assert client is not None, "use the executor as a context manager"
        futures = {client.submit(fn, task, key=f"truss-des-run-{task.key}", pure=False): task for task in tasks}
        for future in as_completed(futures, loop=client.loop):
            task = futures.pop(future)
            try:
                yield task, future.result()
            except KilledWorker as exc:
                yield task, WorkerLost(f"Dask gave up on this run after its workers died: {exc}")
            except Exception as exc:  # noqa: BLE001 - reported per run, like the other executors
                yield task, exc
            future.release()

    def abort(self) -> None:
        """Cancel what has not finished; a run already running on a worker completes and is kept."""
        if self._client is not None:
            self._client.close()
            self._client = None


def check_executor(name: str, workers: int | None = None, scheduler: str | None = None) -> None:
    """Refuse an unknown executor, a bad worker count or Dask without a scheduler address, connecting
    to nothing: ``sweep --dry-run`` checks the options a real sweep would refuse, before anything else."""
    if name not in EXECUTORS:
        raise ConfigError(f"--executor: unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
    if workers is not None:
        check_workers(workers)
    if name == "dask" and not scheduler:
        raise ConfigError(DASK_NEEDS_SCHEDULER)


DASK_NEEDS_SCHEDULER = "--executor dask needs --scheduler tcp://HOST:PORT (a running dask scheduler)"


def make_executor(name: str, workers: int | None = None, scheduler: str | None = None):
    """The executor called ``name`` (``local``, ``process`` or ``dask``), validated."""
    check_executor(name, workers, scheduler)
    if name == "local":
        return LocalExecutor()
    if name == "process":
        return ProcessExecutor(default_workers() if workers is None else workers)
    return DaskExecutor(scheduler or "")
