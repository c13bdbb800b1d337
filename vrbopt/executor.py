"""One seam for the independent work of a solve: transitions, parts of the check grid, parts of
the certificate, parts of the tables.

An executor maps a module-level function over tasks and yields the results in task order. The
tasks are cut the same way whatever runs them, and each result depends on its task only, so the
outcome is bit-identical with one process, several local processes or a Dask cluster.

- :class:`Serial`: in this process (``--workers 1``).
- :class:`LocalProcesses`: a pool of fresh worker processes on this machine (``--workers N``;
  the default is one per core). The pool starts at the first map of more than one task worth
  sending (small work stays in this process: starting workers costs about a second).
- :class:`DaskCluster`: a Dask distributed scheduler (``--scheduler ADDRESS``); its ``Client`` is
  the executor (the ``cluster`` extra: ``pip install "vrbopt[cluster]"``).

At most ``window`` tasks are in flight at once (two per worker by default), so results that are
not yet consumed never pile up: memory stays bounded by the task size.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from itertools import chain, islice
from typing import Any

from .errors import UsageError

#: BLAS thread settings the workers are started with (read when their numpy loads): one thread
#: each, the workers are the parallelism (more would spin against each other on the cores).
_ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def _malloc_trim():
    """glibc's malloc_trim, or None elsewhere."""
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


_TRIM = _malloc_trim()


def release_memory() -> None:
    """Give freed heap memory back to the system (glibc; elsewhere nothing). The tasks allocate
    and free blocks of tens of megabytes (a part's text or columns); without this, glibc keeps
    them in the heap and a long show's resident memory creeps up with the number of parts."""
    if _TRIM is not None:
        _TRIM(0)


def _run_task(fn: Callable, task: Any) -> Any:
    """A task in a worker, its freed memory given back when it is done."""
    result = fn(task)
    release_memory()
    return result


_PR_SET_PDEATHSIG = 1


def _start_worker() -> None:
    """Worker start-up: Ctrl-C is left to the parent, which stops the pool (a worker prints
    nothing), and a worker whose parent is gone (killed, even with -9) dies with it instead of
    finishing its task for nobody."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # Linux: the kernel kills the worker with its parent, even mid-task in C code holding the GIL
        if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL) == 0:
            return
    except (OSError, AttributeError):
        pass
    parent = os.getppid()  # elsewhere: a watcher, within a second once the GIL is free

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class Serial:
    """Every task in this process, in order."""

    workers = 1
    #: Whether tasks run apart from this process but on its file system, so that a large result
    #: is cheaper left in a file than sent back (see :func:`vrbopt.outputs.tables.write_setpoints_csv`).
    shares_files = False

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        """fn over the tasks, results in order. ``worthwhile`` False: the tasks are too small to
        pay for sending them away (a local pool runs them here; a cluster asked for runs them)."""
        for task in tasks:
            yield fn(task)
            release_memory()

    def start(self, warm: Callable[[], Any]) -> None:
        """Nothing to start here."""

    def close(self, abort: bool = False) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.close(abort=kind is not None)

    def __str__(self) -> str:
        return "1 process"


def _windowed(submit: Callable, result: Callable, fn: Callable, tasks: Iterable, window: int) -> Iterator[Any]:
    """Results of fn over tasks in order, with at most ``window`` submitted and not yet taken."""
    pending: deque = deque()
    for task in tasks:
        pending.append(submit(_run_task, fn, task))
        if len(pending) >= window:
            yield result(pending.popleft())
            release_memory()  # the caller is done with the previous result
    while pending:
        yield result(pending.popleft())
        release_memory()


class LocalProcesses(Serial):
    """A pool of ``workers`` fresh processes (spawned: no state inherited from this one)."""

    shares_files = True

    def __init__(self, workers: int):
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def start(self, warm: Callable[[], Any]) -> None:
        """Start the workers now, each running ``warm`` (a function of a module that imports what
        the tasks need) in the background while this process goes on: for work known to be large
        enough to be spread."""
        pool = self._get_pool()
        for _ in range(self.workers):
            pool.submit(warm)

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            os.environ.update(_ONE_THREAD)  # inherited by the workers spawned from now on
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_start_worker)
        return self._pool

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        tasks = iter(tasks)
        first = list(islice(tasks, 2))
        if len(first) <= 1 or self.workers <= 1 or not worthwhile:
            yield from Serial.map(self, fn, chain(first, tasks))
            return
        tasks = chain(first, tasks)
        yield from _windowed(self._get_pool().submit, lambda f: f.result(), fn, tasks, window or 2 * self.workers)

    def close(self, abort: bool = False) -> None:
        """Stop the pool: after its tasks, or (``abort``) at once, killing the workers."""
        if self._pool is not None:
            if abort:
                for process in list(getattr(self._pool, "_processes", {}).values()):
                    process.kill()
            self._pool.shutdown(wait=not abort, cancel_futures=True)
            self._pool = None

    def __str__(self) -> str:
        return f"{self.workers} local processes"


class DaskCluster(Serial):
    """The workers of a Dask distributed scheduler at ``address`` (or a ``Client`` given)."""

    def __init__(self, address: str | None = None, client=None):
        if client is None:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError("--scheduler: Dask is not installed (pip install \"vrbopt[cluster]\")") from None
            try:
                client = Client(address, timeout="5s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"--scheduler: {address}: cannot reach the scheduler ({exc})") from None
            self._own = True
        else:
            self._own = False
        self.client = client
        self.workers = max(1, sum(client.nthreads().values()))

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        submit = lambda f, *a: self.client.submit(f, *a, pure=False)  # noqa: E731
        yield from _windowed(submit, lambda f: f.result(), fn, tasks, window or 2 * self.workers)

    def close(self, abort: bool = False) -> None:
        if self._own:
            self.client.close()

    def __str__(self) -> str:
        return f"Dask at {self.client.scheduler.address} ({self.workers} worker threads)"


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Serial:
    """The executor the command line asks for: a Dask scheduler's address, else ``workers`` local
    processes (default: one per core), one meaning this process alone."""
    if scheduler:
        return DaskCluster(scheduler)
    n = workers if workers is not None else (os.cpu_count() or 1)
    return Serial() if n <= 1 else LocalProcesses(n)
