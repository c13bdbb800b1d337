"""The executor seam: one process, local worker processes and a Dask cluster give bit-identical
results, because the tasks are cut the same way whatever runs them."""

from __future__ import annotations

import pytest
from conftest import PROBLEMS

from vrbopt import certificate, load_show, pipeline, solve_show
from vrbopt.cli import main
from vrbopt.executor import DaskCluster, LocalProcesses, Serial
from vrbopt.outputs import columns, tables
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
    """Local workers leave their parts in files beside the table; when the table fails half way
    (here the second part's copy), neither the table nor a part nor their folder is left."""
    result = solve_show(load_show(PROBLEMS / "grid_25.yaml"))
    copied = []

    def failing(dst, src, size):
        if copied:
            raise OSError(28, "No space left on device")
        copied.append(src)
        real(dst, src, size)

    real = tables.append_file
    monkeypatch.setattr(tables, "append_file", failing)
    with LocalProcesses(2) as local, pytest.raises(OSError, match="No space"):
        tables.write_setpoints_csv(result, tmp_path / "setpoints.csv", local)
    assert copied and list(tmp_path.iterdir()) == []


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
from vrbopt.executor import dynamic_allocator

def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):  # 1 MiB arrays, written then freed: mapped afresh each time, or reused
        a = np.ones(1 << 17)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

fixed = faults()
done = dynamic_allocator()
print(fixed, done, faults(), dynamic_allocator())
"""


def test_a_worker_started_with_dasks_malloc_threshold_gets_the_dynamic_allocator_back():
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which pins glibc's mmap
    threshold at 128 KiB: every 1 MiB array then faults its 256 pages in afresh. After
    dynamic_allocator() (run once before a worker's first task) the heap reuses them; without the
    variable it changes nothing."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run([sys.executable, "-c", FAULTS], env=env, capture_output=True, text=True, check=True).stdout
    fixed, done, dynamic, again = out.split()
    assert int(fixed) >= 200 * 200 and done == "True" and int(dynamic) < 2_000 and again == "False", out
    env.pop("MALLOC_TRIM_THRESHOLD_")
    out = subprocess.run([sys.executable, "-c", FAULTS], env=env, capture_output=True, text=True, check=True).stdout
    plain, done, _, _ = out.split()
    assert int(plain) < 2_000 and done == "False", out
