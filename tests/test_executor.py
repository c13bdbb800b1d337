"""The executor seam: one process, local worker processes and a Dask cluster give bit-identical
results, because the tasks are cut the same way whatever runs them."""

from __future__ import annotations

import os
import signal
from functools import partial

import pytest
from conftest import PROBLEMS

from vrbopt import certificate, load_show, pipeline, solve_show
from vrbopt.cli import main
from vrbopt.errors import ExecutionError
from vrbopt.executor import DaskCluster, LocalProcesses, Serial
from vrbopt.outputs import columns, files, tables
from vrbopt.outputs.tables import write_outputs


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture
def small_tasks(monkeypatch):
    """Cut the work into many small tasks, so every stage really is spread over the workers."""
    monkeypatch.setattr(pipeline, "CHUNK_SAMPLES", 2_000)
    monkeypatch.setattr(pipeline, "CHUNKS_PER_TASK", 3)
    monkeypatch.setattr(columns, "WRITE_CHUNKS_PER_TASK", 1)
    monkeypatch.setattr(certificate, "CERTIFY_CHUNK", 5_000)
    monkeypatch.setattr(tables, "COMPILED_MIN_ROWS", 0)  # the CSV rows printed by the kernel, in the workers


def _failing_paper_show(tmp_path):
    text = (PROBLEMS / "paper_airshow.yaml").read_text()
    text = text.replace("{transition: tri_xy, duration_s: 3}", "{transition: tri_xy, duration_s: 0.3}")
    text = text.replace("{hold: line_y, duration_s: 8}", "{hold: line_y, duration_s: 10.7}")
    (tmp_path / "fail.yaml").write_text(text)
    return load_show(tmp_path / "fail.yaml")


@pytest.mark.slow
def test_one_process_local_processes_and_dask_agree_bit_for_bit(tmp_path, small_tasks):
    distributed = pytest.importorskip("distributed")
    shows = {"grid_25": load_show(PROBLEMS / "grid_25.yaml"), "failing": _failing_paper_show(tmp_path)}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client, LocalProcesses(2) as local:
        executors = {"serial": Serial(), "local": local, "dask": DaskCluster(client=client)}
        for show_name, show in shows.items():
            got = {}
            for name, executor in executors.items():
                result = solve_show(show, executor=executor)
                write_outputs(result, tmp_path / show_name / name, timings=False, executor=executor)
                write_outputs(result, tmp_path / show_name / f"{name}-pq", timings=False, executor=executor,
                              table_format="parquet")
                got[name] = _files(tmp_path / show_name / name) | _files(tmp_path / show_name / f"{name}-pq")
            assert got["serial"] == got["local"] == got["dask"], show_name
        assert local._pool is not None  # the pool really ran tasks
    assert result.diagnostics.violations  # the failing show's violations are part of what agreed


def test_a_table_that_fails_half_way_leaves_nothing(tmp_path, small_tasks, monkeypatch):
    """Local workers write their parts into the table in turn; when the table fails half way (here
    after its first part, while the workers hold later ones), neither the table nor a turn file nor
    their folder is left, and the waiting workers stop."""
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    taken = []

    def failing(parts, **kwargs):
        for part in parts:
            taken.append(part)
            raise OSError(28, "No space left on device")
        yield from ()

    monkeypatch.setattr(tables, "progress", failing)
    with LocalProcesses(2) as local, pytest.raises(OSError, match="No space"):
        tables.write_setpoints_csv(result, tmp_path / "setpoints.csv", local)
    assert taken and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("direct", [False, True], ids=["page cache", "direct I/O"])
def test_a_table_written_in_turn_is_the_serial_table_and_its_digest_is_remembered(tmp_path, small_tasks, direct,
                                                                                  workers, monkeypatch):
    """The parent reads each part back as its task returns, for the manifest's digest: the
    remembered digest is the file's, and the file is the table one process writes, through the
    page cache and with direct I/O (the last part's last bytes written by the parent), with 2
    workers and with 1 (which runs the parts in the parent itself)."""
    import hashlib

    probe = tmp_path / "probe"
    probe.write_bytes(b"")
    if direct and not files.takes_direct_io(probe):
        pytest.skip("this file system takes no direct I/O")
    probe.unlink()
    chosen = []
    monkeypatch.setattr(tables, "takes_direct_io", lambda path: chosen.append(path) or direct)
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    with LocalProcesses(workers) as local:
        path = tables.write_setpoints_csv(result, tmp_path / "setpoints.csv", local)
    data = path.read_bytes()
    assert columns.row_tasks(result)[1] > 5
    assert data == b"".join(bytes(part) for part in tables.setpoints_csv(result))
    assert len(chosen) == 1 and len(data) % files.DIRECT_ALIGN  # a last part that ends short of a page
    st = path.stat()
    assert files._WRITTEN[(st.st_dev, st.st_ino)][1] == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def test_a_read_back_that_fails_fails_the_table_and_leaves_nothing(tmp_path, small_tasks, monkeypatch):
    """The parts are read back for the digest by a thread while the next ones are made: a read
    that fails there (an I/O error) fails the table with that error, and neither the table nor
    a turn file nor their folder is left."""
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    real, calls = tables._read_back, []

    def failing(fd, block, digest, size, end):
        calls.append(end)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        return real(fd, block, digest, size, end)

    monkeypatch.setattr(tables, "_read_back", failing)
    with pytest.raises(OSError, match="Input/output error"):
        tables.write_setpoints_csv(result, tmp_path / "setpoints.csv", Serial())
    assert len(calls) == 2 and list(tmp_path.iterdir()) == []


def test_a_file_system_without_direct_io_is_told_apart(tmp_path, monkeypatch):
    """takes_direct_io tries a page; a file system that refuses O_DIRECT (EINVAL at open, as
    tmpfs did before Linux 6.6) is answered False and the file is left as it was."""
    import errno

    path = tmp_path / "table"
    path.write_bytes(b"")
    capable = files.takes_direct_io(path)  # ext4, this machine's disk: True
    assert path.read_bytes() == b""
    real_open = os.open

    def refusing(name, flags, *args):
        if flags & os.O_DIRECT:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_open(name, flags, *args)

    monkeypatch.setattr(files.os, "open", refusing)
    assert files.takes_direct_io(path) is False and path.read_bytes() == b""
    if not capable:
        pytest.skip("this file system takes no direct I/O: the refusal above was the real one's")


def _die_at_part_3(indexed_task, **kwargs):  # a table's task whose worker is killed (the OOM killer)
    if indexed_task[0] == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return tables._placed_setpoint_task(indexed_task, **kwargs)


class _DyingWorkers(LocalProcesses):
    def map(self, fn, tasks, window=None, worthwhile=True):
        return super().map(partial(_die_at_part_3, **fn.keywords), tasks, window, worthwhile)


def test_a_worker_killed_while_the_table_is_written_leaves_nothing(tmp_path, small_tasks):
    """Part 3's worker is killed while the other worker holds a later part waiting for its turn:
    a typed error, and neither the table nor a turn file nor their folder is left."""
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    assert columns.row_tasks(result)[1] > 5
    with _DyingWorkers(2) as local, pytest.raises(ExecutionError, match="a local worker process died"):
        tables.write_setpoints_csv(result, tmp_path / "setpoints.csv", local)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("direct", [False, True], ids=["page cache", "direct I/O"])
def test_parts_are_written_in_turn_whichever_is_computed_first(tmp_path, small_tasks, monkeypatch, direct):
    """Part 1, computed first, waits for part 0's end, then writes after it: the table is the
    header and the parts in order, byte for byte as one process prints them, and only the last
    part's turn file is left for the caller's clean-up. Through the page cache each part is
    handed to the disk as it is written; with direct I/O whole pages are written and each part's
    last bytes short of a page wait in its turn file for the next part (part 0 writes the
    header). A part waiting in an abandoned table (its folder renamed away) stops with an error
    instead of waiting for ever."""
    import threading
    import time
    import types

    polling = threading.Event()  # set by a part's first look that finds no turn yet: it waits

    def sleep(seconds):
        polling.set()
        time.sleep(seconds)

    monkeypatch.setattr(tables, "time", types.SimpleNamespace(sleep=sleep))
    handed = []  # the ranges handed to the disk as they are written
    monkeypatch.setattr(tables, "start_writeback", lambda fd, offset, length: handed.append((offset, length)))
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    tasks, n_tasks = columns.row_tasks(result)
    first, second = next(tasks), next(tasks)
    table, turns = tmp_path / "table.csv", tmp_path / "turns"
    turns.mkdir()
    table.write_bytes(b"")
    if direct and not files.takes_direct_io(table):
        pytest.skip("this file system takes no direct I/O")
    header = b"" if direct else tables._SETPOINT_HEADER
    table.write_bytes(header)
    ends = {}
    waiting = threading.Thread(target=lambda: ends.setdefault(1, tables._placed_setpoint_task(
        (1, second), compiled=True, table=str(table), turns=str(turns), direct=direct)))
    waiting.start()
    assert polling.wait(120.0)  # a bound for a broken build only: the wait takes milliseconds
    assert waiting.is_alive() and table.stat().st_size == len(header)  # part 1 waits
    ends[0] = tables._placed_setpoint_task((0, first), compiled=True, table=str(table), turns=str(turns),
                                           direct=direct)
    waiting.join()
    (end_0, tail_0), (end_1, tail_1) = ends[0], ends[1]
    serial = b"".join(bytes(part) for part in tables.setpoints_csv(result))
    assert n_tasks > 2 and end_1 < len(serial)
    assert serial[end_0:end_1] == tables._setpoint_task(second, True)  # part 1 right after part 0
    assert table.read_bytes() == serial[:end_1 - len(tail_1)]
    assert sorted(p.name for p in turns.iterdir()) == ["1"]
    assert (turns / "1").read_bytes() == b"%d\n" % end_1 + tail_1
    start = len(tables._SETPOINT_HEADER)
    if direct:
        assert handed == [] and 0 < len(tail_0) < files.DIRECT_ALIGN and 0 < len(tail_1) < files.DIRECT_ALIGN
        assert (end_0 - len(tail_0)) % files.DIRECT_ALIGN == (end_1 - len(tail_1)) % files.DIRECT_ALIGN == 0
        assert tail_1 == serial[end_1 - len(tail_1):end_1]
    else:
        assert tail_0 == tail_1 == b"" and handed == [(start, end_0 - start), (end_0, end_1 - end_0)]

    polling.clear()
    failed = []
    waiting = threading.Thread(target=lambda: failed.append(pytest.raises(RuntimeError, tables._placed_setpoint_task,
        (5, second), compiled=True, table=str(table), turns=str(turns), direct=direct)))
    waiting.start()
    assert polling.wait(120.0)  # a bound for a broken build only: the wait takes milliseconds
    turns.rename(tmp_path / "gone")
    waiting.join()
    assert failed and "abandoned" in str(failed[0].value) and table.read_bytes() == serial[:end_1 - len(tail_1)]


def test_workers_flag_gives_the_same_files(tmp_path):
    spec = PROBLEMS / "grid_25.yaml"
    for n in (1, 2):
        assert main(["solve", str(spec), "--out", str(tmp_path / str(n)), "--no-timings", "--workers", str(n),
                     "--quiet"]) == 0
    assert _files(tmp_path / "1") == _files(tmp_path / "2")


@pytest.mark.parametrize("flags, message", [(["--workers", "0"], "--workers: 0 must be in 1..256"),
                                            (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler: tcp://127.0.0.1:9")])
def test_bad_executor_flags_are_named(tmp_path, capsys, flags, message):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), *flags]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()



FAULTS = """
import resource, sys
import numpy as np
from vrbopt.executor import task_allocator

def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):  # 1 MiB arrays, written then freed: mapped afresh each time, or reused
        a = np.ones(1 << 17)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

fixed = faults()
done = task_allocator()
print(fixed, done, faults(), task_allocator())
"""


def test_a_worker_started_with_dasks_malloc_threshold_gets_a_heap_for_its_arrays():
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which pins glibc's mmap
    threshold at 128 KiB: every 1 MiB array then faults its 256 pages in afresh. After
    task_allocator() (run once before a worker's first task) the heap reuses them."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run([sys.executable, "-c", FAULTS], env=env, capture_output=True, text=True, check=True).stdout
    fixed, done, dynamic, again = out.split()
    assert int(fixed) >= 200 * 200 and done == "True" and int(dynamic) < 2_000 and again == "False", out


TOP = """
import resource, sys
import numpy as np
from vrbopt import executor

def part():  # a table task's text and columns: 12 arrays of 2 MiB written, then freed together
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        held = [np.ones(1 << 18) for _ in range(12)]
        del held
        executor.release_memory()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

held = np.ones(1 << 18)  # glibc's threshold raised by a first free: the arrays come from the heap
del held
if sys.argv[1] == "set":
    executor.task_allocator()
part()  # the first part's pages are new either way
print(part())
"""


def test_a_tasks_memory_freed_at_the_top_of_the_heap_serves_the_next_task():
    """A part's arrays freed together leave 24 MiB free at the heap's top: glibc's own free()
    trims it (past twice its mmap threshold) and the next part faults every page in again (a
    quarter of a big table's time went to it); with task_allocator() the pages are reused."""
    import subprocess
    import sys

    from vrbopt import executor

    if executor._glibc("mallopt") is None:
        pytest.skip("glibc's mallopt is not here")
    counts = {}
    for mode in ("set", "glibc"):
        out = subprocess.run([sys.executable, "-c", TOP, mode], capture_output=True, text=True, check=True).stdout
        counts[mode] = int(out)
    assert counts["glibc"] > 20 * 6_000 and counts["set"] < 2_000, counts  # 24 MiB are 6,144 pages


KEEP = """
import os, resource
import numpy as np
from vrbopt import executor

def resident():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

def tasks(n, arrays):  # a table task's allocations: 2 MiB arrays written, then freed
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        held = [np.ones(1 << 18) for _ in range(arrays)]
        del held
        executor.release_memory()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

# as in a worker: glibc's threshold raised by a first free, a task's arrays come from the heap
held = np.ones(1 << 18)
del held
# what a task frees lies below memory still in use (free() itself trims a free top of the heap)
held = [np.ones(1 << 18) for _ in range(40)]
above = np.ones(1 << 18)
del held
kept = tasks(20, 40)  # 80 MiB a task, under KEEP_FREE_BYTES: the same pages serve the next task
held = [np.ones(1 << 18) for _ in range(200)]  # 400 MiB, more than KEEP_FREE_BYTES
above_too = np.ones(1 << 18)
full = resident()
del held
executor.release_memory()
given = full - resident()
executor.KEEP_FREE_BYTES = 0
back = tasks(20, 40)  # everything given back after each task: faulted in again
print(kept, given, back)
"""


def test_a_worker_keeps_a_tasks_freed_memory_for_the_next_but_gives_back_more():
    """After each task a process gives freed heap memory back only once it holds more than
    KEEP_FREE_BYTES of it: a table's tasks reuse the same pages (given back every time, each
    task's 80 MiB were faulted in and zeroed afresh: a fifth of a big table's system time), and
    a task that frees 400 MiB still gives them back."""
    import subprocess
    import sys

    from vrbopt import executor

    if executor._MALLINFO2 is None or executor._TRIM is None:
        pytest.skip("glibc's mallinfo2 and malloc_trim are not here")
    out = subprocess.run([sys.executable, "-c", KEEP], capture_output=True, text=True, check=True).stdout
    kept, given, back = (int(x) for x in out.split())
    assert kept < 2_000 and back > 20 * 15_000, out  # 80 MiB are 20,480 pages
    assert given > 300 << 20, out
