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
import logging
import multiprocessing
import os
import resource
import signal
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from itertools import chain, islice
from typing import Any

from . import __version__
from .errors import ExecutionError, UsageError
from .signals import deferred

#: BLAS thread settings the workers are started with (read when their numpy loads): one thread
#: each, the workers are the parallelism (more would spin against each other on the cores).
_ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def _glibc(name: str):
    """A function of glibc (``malloc_trim``, ``mallopt``), or None elsewhere."""
    try:
        return getattr(ctypes.CDLL("libc.so.6"), name)
    except (OSError, AttributeError):
        return None


_TRIM = _glibc("malloc_trim")


class _MallInfo2(ctypes.Structure):
    """glibc's ``struct mallinfo2`` (2.33 and later): sizes in bytes."""

    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


_MALLINFO2 = _glibc("mallinfo2")
if _MALLINFO2 is not None:
    _MALLINFO2.restype = _MallInfo2

#: Free heap memory a process keeps for its next task instead of giving it back (bytes): a task
#: of a big table allocates tens of megabytes, and memory given back is faulted in again and
#: zeroed by the kernel.
KEEP_FREE_BYTES = 256 << 20


def release_memory() -> None:
    """Give freed heap memory back to the system (glibc; elsewhere nothing) once more than
    :data:`KEEP_FREE_BYTES` of it is held. The tasks allocate and free blocks of tens of
    megabytes (a part's text or columns); without this, glibc keeps them in the heap and a long
    show's resident memory creeps up with the number of parts."""
    if _TRIM is None:
        return
    if _MALLINFO2 is not None and _MALLINFO2().fordblks <= KEEP_FREE_BYTES:
        return
    _TRIM(0)


#: glibc's mallopt parameters, and the ceilings its dynamic thresholds reach on 64-bit systems.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_CEILING, _TRIM_CEILING = 32 << 20, 64 << 20
_allocator_set = False


def task_allocator() -> bool:
    """Set glibc's allocator for the tasks of the process that runs them, a worker or this one
    (once; glibc only), returns whether it did: arrays up to 32 MiB from the heap, and up to 64
    MiB free at the heap's top kept there (the ceilings glibc's dynamic thresholds reach), beyond
    what :func:`release_memory` keeps after each task.

    Left alone, glibc trims the heap's top in free() once more than twice its mmap threshold
    (about 20 MB after a table's first part) lies free there: a table task's text and columns,
    freed together at the end of a part, were given back and faulted in again by the next, 770,000
    page faults and 2.2 s of kernel time per 2.9 GB table with 2 workers (a quarter of the
    table's time). Dask's nanny also starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which
    turns off the dynamic mmap threshold (128 KiB for good: every array a fresh mmap, the checks
    5x slower); this sets both thresholds either way."""
    global _allocator_set
    if _allocator_set:
        return False
    _allocator_set = True
    mallopt = _glibc("mallopt")
    return mallopt is not None and bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_CEILING)) \
        and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_CEILING))


def _run_task(fn: Callable, task: Any) -> Any:
    """A task in a worker (the allocator set for tasks, :func:`task_allocator`), its freed
    memory beyond :data:`KEEP_FREE_BYTES` given back when it is done."""
    task_allocator()
    result = fn(task)
    release_memory()
    return result


_PR_SET_PDEATHSIG = 1


def _start_worker(parent: int) -> None:
    """Worker start-up: Ctrl-C and SIGTERM are left to the parent, which stops the pool (a worker
    prints nothing), and a worker whose parent is gone (killed, even with -9) dies with it instead
    of finishing its task for nobody. ``parent`` is the pid that started the pool: a parent that
    died while this worker was starting (before the death signal was armed) is seen here."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:  # Linux: the kernel kills the worker with its parent, even mid-task in C code holding the GIL
        armed = ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL) == 0
    except (OSError, AttributeError):
        armed = False
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    if armed:
        return
    # elsewhere: a watcher, within a second once the GIL is free

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class Serial:
    """Every task in this process, in order."""

    workers = 1
    #: Whether tasks run on this process's file system (here, or in local workers), so that a
    #: large result is written into its file by the task (see
    #: :func:`vrbopt.outputs.tables.write_setpoints_csv`) instead of handed back to be written.
    shares_files = True

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        """fn over the tasks, results in order. ``worthwhile`` False: the tasks are too small to
        pay for sending them away (a local pool runs them here; a cluster asked for runs them)."""
        task_allocator()  # this process runs the tasks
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

    def __init__(self, workers: int):
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def start(self, warm: Callable[[], Any]) -> None:
        """Start the workers now, each running ``warm`` (a function of a module that imports what
        the tasks need) in the background while this process goes on: for work known to be large
        enough to be spread."""
        for _ in range(self.workers):
            self._submit(warm)

    def _submit(self, fn: Callable, *args: Any):
        """Submit a task, with SIGINT and SIGTERM deferred to its end (:mod:`vrbopt.signals`): a
        submit may spawn a worker, and a spawn cut half-way left the child reading a truncated
        start-up message (a traceback on the command's stderr)."""
        with deferred():
            return self._get_pool().submit(fn, *args)

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            os.environ.update(_ONE_THREAD)  # inherited by the workers spawned from now on
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_start_worker, initargs=(os.getpid(),))
        return self._pool

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        tasks = iter(tasks)
        first = list(islice(tasks, 2))
        if len(first) <= 1 or self.workers <= 1 or not worthwhile:
            yield from Serial.map(self, fn, chain(first, tasks))
            return
        tasks = chain(first, tasks)
        try:
            yield from _windowed(self._submit, lambda f: f.result(), fn, tasks, window or 2 * self.workers)
        except BrokenProcessPool:
            raise ExecutionError(f"a local worker process died during the run ({self._deaths()})") from None

    def _deaths(self) -> str:
        """How the pool's workers ended, as far as the pool knows ("killed by SIGKILL")."""
        codes = sorted({p.exitcode for p in (getattr(self._pool, "_processes", None) or {}).values()
                        if p.exitcode not in (None, 0)})
        if not codes:
            return "it was killed or ran out of memory"
        return ", ".join(f"killed by {signal.Signals(-c).name}" if c < 0 and -c in signal.valid_signals()
                         else f"exit status {c}" for c in codes)

    def close(self, abort: bool = False) -> None:
        """Stop the pool: after its tasks, or (``abort``) at once, killing the workers."""
        if self._pool is not None:
            if abort:
                for process in list((getattr(self._pool, "_processes", None) or {}).values()):
                    process.kill()
            self._pool.shutdown(wait=not abort, cancel_futures=True)
            self._pool = None

    def __str__(self) -> str:
        return f"{self.workers} local processes"


#: Seconds the command waits for a Dask scheduler to connect and answer, and for its first worker.
DASK_CONNECT_S, DASK_FIRST_WORKER_S = 10.0, 30.0
#: Seconds one task may take on the cluster before the run is abandoned as stalled: a task is at
#: most a transition's NLP or one part of the checks or tables (seconds to a few minutes here),
#: so ten minutes without a result means the cluster stopped working, not that it is slow.
DASK_TASK_S = 600.0
#: Seconds the cluster may have no worker at all during a run before it counts as lost.
DASK_NO_WORKER_S = 30.0
#: Address schemes the command supports (plain TCP; ``host:port`` means tcp://host:port).
DASK_SCHEMES = ("tcp",)


def _dask_address(address: str) -> tuple[str, str, int]:
    """(address, host, port) of ``--scheduler``, or a UsageError naming what is wrong."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in DASK_SCHEMES:
        raise UsageError(f"--scheduler: {address}: the {scheme}:// protocol is not supported "
                         "(use tcp://HOST:PORT)")
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--scheduler: {address}: not a HOST:PORT address (e.g. tcp://10.0.0.5:8786)")
    return f"tcp://{rest}", host, int(port)


def _probe_dask(address: str, host: str, port: int, timeout_s: float) -> None:
    """Connect to ``host:port`` and read the greeting a Dask scheduler sends first (its comm
    handshake: a frame count and frame lengths, distributed/comm/tcp.py and utils.py), with a
    deadline. distributed's own connect waits for that greeting without one, so a peer that
    accepts and stays silent would hang the command, and a peer of another protocol (an HTTP
    server) makes it read a garbage length ("Unable to allocate 3.07 EiB")."""
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise UsageError(f"--scheduler: {address}: cannot reach the scheduler ({exc.strerror or exc})") from None
    deadline = time.monotonic() + timeout_s

    def read(n: int) -> bytes:
        data = b""
        while len(data) < n:
            sock.settimeout(max(1e-3, deadline - time.monotonic()))
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("the peer closed the connection")
            data += chunk
        return data

    with sock:
        try:
            (total,) = struct.unpack("<Q", read(8))
            if not 16 <= total <= 1 << 20:
                raise ValueError
            body = read(total)
            (frames,) = struct.unpack_from("<Q", body)
            lengths = struct.unpack_from(f"<{frames}Q", body, 8) if 1 <= frames <= 64 else None
            if lengths is None or 8 * (frames + 1) + sum(lengths) != total:
                raise ValueError
        except TimeoutError:
            raise UsageError(f"--scheduler: {address}: the peer accepted the connection but sent no Dask greeting "
                             f"within {timeout_s:g} s (not a Dask scheduler, or a hung one)") from None
        except (ValueError, struct.error, ConnectionError, OSError):
            raise UsageError(f"--scheduler: {address}: the peer does not speak Dask's protocol "
                             "(not a Dask scheduler)") from None


def _in_thread(call: Callable[[], Any], timeout_s: float) -> tuple[bool, Any]:
    """(finished, result or exception) of ``call`` run in a daemon thread for at most ``timeout_s``:
    for the cluster calls that take no timeout of their own."""
    box: list = []

    def run() -> None:
        try:
            box.append((True, call()))
        except BaseException as exc:  # handed to the caller
            box.append((False, exc))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if not box:
        return False, None
    ok, value = box[0]
    if not ok:
        raise value
    return True, value


#: A function, compiled outside any importable module so that it is sent by value, that says
#: whether a worker can import vrbopt and which version it has.
_VERSION_PROBE = ("def probe():\n"
                  "    try:\n"
                  "        import vrbopt\n"
                  "    except Exception as exc:\n"
                  "        return 'cannot import vrbopt: ' + type(exc).__name__ + ': ' + str(exc)\n"
                  "    return 'vrbopt ' + vrbopt.__version__\n")


class DaskCluster(Serial):
    """The workers of a Dask distributed scheduler at ``address`` (or a ``Client`` given).

    Every wait on the cluster has a deadline: connecting (the scheduler's greeting, then the
    client, :data:`DASK_CONNECT_S`), the first worker (:data:`DASK_FIRST_WORKER_S`), each worker's
    vrbopt version (checked on connect: a worker that cannot import vrbopt, or has another
    version, is refused before any work), and each task during the run (:data:`DASK_TASK_S`; a
    cluster left with no worker for :data:`DASK_NO_WORKER_S` is lost). A problem before the work
    is a UsageError (exit 2); one during it an ExecutionError (exit 1)."""

    shares_files = False  # a worker may be on another machine

    def __init__(self, address: str | None = None, client=None):
        if client is None:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError("--scheduler: Dask is not installed (pip install \"vrbopt[cluster]\")") from None
            full, host, port = _dask_address(address or "")
            # the command's own lines say what happened; distributed's log would add tracebacks
            # (a lost scheduler's reconnection attempts) to stderr
            for name in ["distributed", *logging.root.manager.loggerDict]:
                if name == "distributed" or name.startswith("distributed."):
                    logging.getLogger(name).setLevel(logging.CRITICAL + 1)
            _probe_dask(address or "", host, port, DASK_CONNECT_S)
            try:
                done, client = _in_thread(lambda: Client(full, timeout=f"{DASK_CONNECT_S:g}s"), DASK_CONNECT_S + 5)
            except Exception as exc:
                raise UsageError(f"--scheduler: {address}: cannot connect ({type(exc).__name__}: {exc})") from None
            if not done:
                raise UsageError(f"--scheduler: {address}: the scheduler did not complete the connection "
                                 f"within {DASK_CONNECT_S + 5:g} s")
            self._own = True
            self.client = client
            try:
                self._check_workers(address or "")
            except BaseException:
                self.close()
                raise
        else:
            self._own = False
            self.client = client
        self.workers = max(1, sum(self.client.nthreads().values()))

    def _check_workers(self, address: str) -> None:
        """At least one worker within :data:`DASK_FIRST_WORKER_S`, each able to import this vrbopt."""
        try:
            self.client.wait_for_workers(1, timeout=DASK_FIRST_WORKER_S)
        except (TimeoutError, OSError) as exc:
            raise UsageError(f"--scheduler: {address}: no worker joined the scheduler within "
                             f"{DASK_FIRST_WORKER_S:g} s ({type(exc).__name__})") from None
        namespace: dict = {"__name__": "vrbopt_worker_probe"}
        exec(_VERSION_PROBE, namespace)  # noqa: S102 (our own constant source)
        want = f"vrbopt {__version__}"
        for worker in sorted(self.client.nthreads()):
            future = self.client.submit(namespace["probe"], pure=False, workers=[worker], allow_other_workers=False)
            try:
                got = future.result(timeout=DASK_FIRST_WORKER_S)
            except Exception as exc:
                raise UsageError(f"--scheduler: {address}: worker {worker} did not run a probe task within "
                                 f"{DASK_FIRST_WORKER_S:g} s ({type(exc).__name__}: {exc})") from None
            if got != want:
                raise UsageError(f"--scheduler: {address}: worker {worker}: {got} (this command runs {want})")

    def _result(self, future) -> Any:
        """A task's result, waited for with the deadlines of the class docstring."""
        from distributed import TimeoutError as DaskTimeout

        start = time.monotonic()
        workerless_since = None
        while True:
            try:
                return future.result(timeout=5.0)
            except (DaskTimeout, TimeoutError):
                pass
            except Exception as exc:
                name = type(exc).__name__
                if name in ("KilledWorker", "CancelledError", "CommClosedError", "FutureCancelledError") \
                        or isinstance(exc, OSError):
                    first = (str(exc).splitlines() or [""])[0]
                    raise ExecutionError(f"the Dask cluster lost the work ({name}: {first})") from None
                raise
            now = time.monotonic()
            if self.client.status not in ("running", "connecting"):
                raise ExecutionError(f"the connection to the Dask scheduler was lost ({self.client.status})")
            done, n = _in_thread(lambda: len(self.client.nthreads()), 10.0)
            if not done:
                raise ExecutionError("the Dask scheduler stopped answering")
            workerless_since = None if n else (workerless_since or now)
            if workerless_since is not None and now - workerless_since > DASK_NO_WORKER_S:
                raise ExecutionError(f"every Dask worker was lost (none for {DASK_NO_WORKER_S:g} s)")
            if now - start > DASK_TASK_S:
                raise ExecutionError(f"a task had no result from the Dask cluster within {DASK_TASK_S:g} s")

    def map(self, fn: Callable, tasks: Iterable, window: int | None = None, worthwhile: bool = True) -> Iterator[Any]:
        submit = lambda f, *a: self.client.submit(f, *a, pure=False)  # noqa: E731
        yield from _windowed(submit, self._result, fn, tasks, window or 2 * self.workers)

    def close(self, abort: bool = False) -> None:
        if self._own:
            _in_thread(lambda: self.client.close(timeout=5), 10.0)
            self._own = False

    def __str__(self) -> str:
        return f"Dask at {self.client.scheduler.address} ({self.workers} worker threads)"


#: Resident memory of one local worker (bytes): the imports (numpy, SciPy, CasADi, the pipeline:
#: 0.20-0.23 GB measured in a spawned worker) plus its tasks' working set, which the task sizes
#: bound (a check or table part of up to a few hundred thousand vehicle-samples: ~0.1 GB).
WORKER_BYTES = 0.35e9


def cores() -> int:
    """Cores this process may run on (its CPU affinity; the machine's count where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def available_memory() -> float | None:
    """Bytes a new process can still take here: MemAvailable, and the cgroup's limit less its use
    where one is set (a container's limit is not in /proc/meminfo); None where neither is known."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(float(line.split()[1]) * 1024)
    except OSError:
        pass
    for limit_file, use_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                 ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file) as a, open(use_file) as b:
                limit, used = a.read().strip(), b.read().strip()
        except OSError:
            continue
        if limit.isdigit() and int(limit) < 1 << 60:
            found.append(float(int(limit) - int(used)))
        break
    try:  # an address-space limit (ulimit -v) applies to each process, not to the pool
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            found.append(float(soft))
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def worker_count(requested: int | None) -> tuple[int, str | None]:
    """Local workers to start for ``--workers requested`` (None: one per core): at most one per
    core and at most as many as fit in 3/4 of the available memory at :data:`WORKER_BYTES` each
    (the main process keeps the rest). Returns the count and, when it is below the request, the
    line that says why."""
    n_cores, memory = cores(), available_memory()
    by_memory = max(1, int(0.75 * memory // WORKER_BYTES)) if memory is not None else n_cores
    n = max(1, min(requested if requested is not None else n_cores, n_cores, by_memory))
    if requested is None or n >= requested:
        return n, None
    why = f"{n_cores} core{'s' if n_cores != 1 else ''}"
    if memory is not None and by_memory < n_cores:
        why = f"{memory / 1e9:.2g} GB available at {WORKER_BYTES / 1e9:.2g} GB a worker"
    return n, f"--workers: {requested} capped to {n} ({why})"


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Serial:
    """The executor the command line asks for: a Dask scheduler's address, else ``workers`` local
    processes (default: one per core; capped by :func:`worker_count`, the caller prints why), one
    meaning this process alone."""
    if scheduler:
        return DaskCluster(scheduler)
    n, _ = worker_count(workers)
    return Serial() if n <= 1 else LocalProcesses(n)
