"""Drone-show scale: per-sample work, table writing, memory against show length, whole shows.

Run from the repository root (the ``cluster`` extra for the Dask line: ``pip install ".[cluster]"``):

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_scale.py [--quick] [--repeat N] [--json]

1. Sampling + flatness + checks on the 1000-vehicle grid at 500 Hz, vehicle-samples per second
   on one core, against the code they replaced (kept as baselines: the evaluation on jets with
   an xyz last axis in ``evaluation_baseline.py``, the per-vehicle bookkeeping of the margins
   below), timed alternately, medians, after checking that both give the same numbers.
2. ``setpoints.csv`` of grid_100: printing evaluated rows by the compiled kernel against Python's
   ``%`` (the printer it replaced) on one core, then the whole table (evaluation and printing)
   with 1 process and 2 warm worker processes, as text (the iterator, parts sent back) and
   written to a new file by ``write_setpoints_csv`` as ``vrbopt solve`` writes it.
3. Peak memory (the whole process tree, sampled every 50 ms) of ``vrbopt solve`` on a hold-only
   1000-vehicle show of 20 s, 1 minute and 3 minutes, 2 workers, CSV and Parquet tables.
4. ``problems/grid_100.yaml`` (100 vehicles, 48 s, 4 optimized transitions): wall and peak with
   1 and 2 workers.
5. ``problems/show_1000.yaml`` (1000 vehicles, 3 minutes, 2 optimized transitions): wall and
   peak with 2 workers: CSV at 5 Hz, Parquet and CSV at 100 Hz (left out with ``--quick``).
6. The files of ``grid_25`` with 1 process, 2 worker processes and a Dask LocalCluster: equal?
7. (after 2) A 2.9 GB setpoints.csv (the 1-minute hold) written and published as ``vrbopt solve``
   does (manifest, fsync) with 1 and 2 workers, against ``cp`` of it with and without fsync, the
   same text made by the same workers and dropped (the ceiling the cores set) and as many bytes
   written straight to the disk past the page cache (the disk's own speed).

Whole runs are single runs (minutes each); the machine is shared, so expect 10-30 % between runs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the machine is shared

import argparse
import hashlib
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "problems"))  # the show generator (make_problems.py)

import make_problems  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the baselines beside this script
import evaluation_baseline  # noqa: E402

from vrbopt import load_show  # noqa: E402
from vrbopt.checks import TOLERANCE, Margin, Violation, _episodes, actuator_quantities, check_actuators  # noqa: E402
from vrbopt.executor import DaskCluster, LocalProcesses, Serial  # noqa: E402
from vrbopt.outputs.columns import part_samples, row_tasks  # noqa: E402
from vrbopt.outputs.numtext import load_kernel  # noqa: E402
from vrbopt.outputs.tables import (  # noqa: E402
    _part_rows,
    setpoint_rows,
    setpoints_csv,
    warm_worker,
    write_outputs,
    write_setpoints_csv,
)
from vrbopt.pipeline import plan_phases, solve_show, solve_vrb  # noqa: E402
from vrbopt.sampling import Grid, evaluate, evaluate_chunks  # noqa: E402


# ------------------------------------------------------------------ the baseline bookkeeping
def baseline_check(t, state, vehicle, names):
    """The margins kept per vehicle in dictionaries (the code before the array table)."""
    margins = {name: {} for name in names}
    violations = []
    cols = np.arange(len(names))
    for quantity, (margin, value, limit) in actuator_quantities(state, vehicle).items():
        k = np.argmin(margin, axis=0)
        worst_m, worst_v, worst_l = margin[k, cols], value[k, cols], limit[k, cols]
        for n, name in enumerate(names):
            margins[name][quantity] = Margin(float(worst_m[n]), float(worst_v[n]), float(worst_l[n]), float(t[k[n]]))
        for n in np.flatnonzero(worst_m < -TOLERANCE):
            for a, b in _episodes(margin[:, n] < -TOLERANCE):
                w = a + int(np.argmin(margin[a : b + 1, n]))
                violations.append(Violation(names[n], quantity, float(t[w]), float(value[w, n]), float(limit[w, n]),
                                            float(t[a]), float(t[b])))
    return margins, violations


def baseline_merge(a, b):
    return {name: {q: (a[name][q] if a[name][q].margin <= b[name][q].margin else b[name][q]) for q in a[name]}
            for name in a}


# ------------------------------------------------------------------ helpers
def tree_rss_kb(pid: int) -> int:
    """Resident memory of a process and all its descendants (kB)."""
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        try:
            with open(f"/proc/{p}/status") as f:
                total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    stack += [int(c) for c in f.read().split()]
        except (OSError, StopIteration):
            continue
    return total


def tree_cpu_s(pid: int) -> float:
    """CPU seconds (user and system) of a process and its living descendants so far, and of
    the children it has waited for (Linux's /proc; the kernel's own flusher threads are not in it)."""
    total, stack = 0.0, [pid]
    tick = os.sysconf("SC_CLK_TCK")
    while stack:
        p = stack.pop()
        try:
            with open(f"/proc/{p}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += sum(int(x) for x in fields[11:15]) / tick  # utime, stime, cutime, cstime
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    stack += [int(c) for c in f.read().split()]
        except OSError:
            continue
    return total


def run_cli(args: list[str]) -> dict:
    """Run ``python -m vrbopt ARGS``: wall time, exit code and the peak memory of its process tree."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "vrbopt", *args, "--quiet", "--no-timings"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=ROOT)
    peak = [0]

    def sample():
        while proc.poll() is None:
            peak[0] = max(peak[0], tree_rss_kb(proc.pid))
            time.sleep(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out, err = proc.communicate()
    sampler.join()
    return {"wall_s": time.perf_counter() - t0, "exit": proc.returncode, "peak_gb": peak[0] / 1e6,
            "first_line": out.decode().splitlines()[0] if out else err.decode()[-300:]}


def digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.name != "manifest.json"}


# ------------------------------------------------------------------ the measurements
def per_sample(spec: Path, repeat: int) -> dict:
    show = load_show(spec)
    vrb, _ = solve_vrb(show)
    _, local = plan_phases(show, vrb)
    names = list(show.vehicle_names)
    grid = Grid.uniform(vrb.start, vrb.end, show.check_rate_hz)
    chunk = 16  # time samples per chunk: 16,000 vehicle-samples, as the pipeline
    starts = range(1000, 1000 + 40 * chunk, chunk)  # 640 samples x 1000 vehicles
    n = len(starts) * chunk * show.n_vehicles

    def ours():  # as the pipeline runs it: the VRB sampled once per span of chunks
        table = None
        for s in evaluate_chunks(vrb, local, grid, show.vehicle, chunk, starts[0], starts[-1] + chunk):
            m, _ = check_actuators(s.t, s.state, show.vehicle, names)
            table = m if table is None else table.merge(m)
        return table.as_dict(names)

    def baseline():  # the evaluation's previous layout and the per-vehicle bookkeeping
        table = None
        for a in starts:
            s = evaluation_baseline.evaluate(vrb, local, grid.times(a, a + chunk), show.vehicle)
            m, _ = baseline_check(s.t, s.state, show.vehicle, names)
            table = m if table is None else baseline_merge(table, m)
        return table

    t = grid.times(starts[0], starts[0] + chunk)
    new, old = evaluate(vrb, local, t, show.vehicle), evaluation_baseline.evaluate(vrb, local, t, show.vehicle)
    assert np.array_equal(new.position, old.position) and all(
        np.array_equal(getattr(new.state, f), getattr(old.state, f)) for f in ("rotation", "body_rate_radps", "rotor_force_n"))
    assert ours() == baseline()  # the same worst margins, entry for entry
    times = {"ours": [], "baseline": []}
    for _ in range(repeat):
        for name, fn in (("ours", ours), ("baseline", baseline)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"vehicle_samples": n, "ours_per_s": n / med["ours"], "baseline_per_s": n / med["baseline"],
            "speedup": med["baseline"] / med["ours"]}


def table_writing(spec: Path, work: Path, repeat: int) -> dict:
    """setpoints.csv of a show: the printing alone (compiled kernel against Python's %, on the same
    evaluated rows), then the whole table (evaluation and printing) on 1 and 2 processes, as text
    and written to a file. Medians of ``repeat`` runs; the workers are started and warm first."""
    show = load_show(spec)
    result = solve_show(show)
    rows = result.output_grid.count * show.n_vehicles
    out = {"rows": rows}
    tasks, _ = row_tasks(result)
    task = next(tasks)
    samples = list(part_samples(task))
    part_rows = sum(s.t.size for s in samples) * show.n_vehicles
    load_kernel()
    times = {"compiled": [], "python": []}
    for _ in range(repeat):
        for name, flag in (("compiled", True), ("python", False)):
            t0 = time.perf_counter()
            texts = [b"".join(setpoint_rows(s, show.vehicle_names, flag)) for s in samples]
            times[name].append(time.perf_counter() - t0)
        assert texts == [b"".join(setpoint_rows(s, show.vehicle_names, True)) for s in samples]
    out["printing"] = {name: part_rows / statistics.median(v) for name, v in times.items()}
    for name, executor in (("1 process", Serial()), ("2 processes", LocalProcesses(2))):
        with executor:
            executor.start(warm_worker)
            list(executor.map(abs, [1, 2]))  # the pool started and warm: time the table, not the start
            text, written = [], []
            for i in range(max(3, repeat // 2)):
                t0 = time.perf_counter()
                size = sum(len(part) for part in setpoints_csv(result, executor))
                text.append(time.perf_counter() - t0)
                # a new file each time, as ``vrbopt solve`` writes into a new folder: renamed over
                # an existing file, ext4 (auto_da_alloc) writes it back to disk first, 0.4-0.7 s here
                path = work / f"setpoints_{i}.csv"
                t0 = time.perf_counter()
                write_setpoints_csv(result, path, executor)
                written.append(time.perf_counter() - t0)
                path.unlink()
            out[name] = {"rows_per_s": rows / statistics.median(text), "file_rows_per_s": rows / statistics.median(written),
                         "bytes": size}
    return out


def disk_speed(spec: Path, work: Path, repeat: int) -> dict:
    """A big setpoints.csv against ``cp`` of the same file, in MB/s: the table's text made by the
    workers and dropped; the table written, then published (manifest and fsync, as ``vrbopt
    solve`` leaves it: on the disk), with 1 and 2 warm workers; ``cp`` of the published table to
    a new file, then fsync-ed; as many bytes written from memory past the page cache (O_DIRECT,
    then fsync: what the disk itself takes). Medians of ``repeat``,
    each from a synced disk. With each, the CPU seconds per GB it cost this process tree (the
    workers' and cp's included): on a machine whose cores are busy making the text, what the
    kernel's write path costs a process decides how near the disk's speed a table can come."""
    from vrbopt.outputs.files import OutputFolder, fsync_path

    result = solve_show(load_show(spec))
    out: dict = {}
    for workers in (1, 2):
        with LocalProcesses(workers) as executor:
            executor.start(warm_worker)
            list(executor.map(abs, range(workers)))
            times: dict[str, list[float]] = {"text only": [], "table": [], "published": [], "cp": [], "cp + fsync": [],
                                             "direct": []}
            cpu: dict[str, list[float]] = {"text only": [], "published": [], "cp + fsync": [], "direct": []}
            for _ in range(repeat):
                # the ceiling the cores set: every part made by the same workers and dropped
                tasks, _ = row_tasks(result)
                c0, t0 = tree_cpu_s(os.getpid()), time.perf_counter()
                made = sum(executor.map(_text_length, tasks, window=workers + 1))
                times["text only"].append(time.perf_counter() - t0)
                cpu["text only"].append(tree_cpu_s(os.getpid()) - c0)
                subprocess.run(["sync"], check=True)
                c0, t0 = tree_cpu_s(os.getpid()), time.perf_counter()
                with OutputFolder(work / "disk", force=True) as folder:
                    write_setpoints_csv(result, folder.path / "setpoints.csv", executor)
                    times["table"].append(time.perf_counter() - t0)
                times["published"].append(time.perf_counter() - t0)
                cpu["published"].append(tree_cpu_s(os.getpid()) - c0)
                table = work / "disk" / "setpoints.csv"
                size = table.stat().st_size
                subprocess.run(["sync"], check=True)
                c0, t0 = tree_cpu_s(os.getpid()), time.perf_counter()
                subprocess.run(["cp", str(table), str(work / "copy.csv")], check=True)
                times["cp"].append(time.perf_counter() - t0)
                fsync_path(work / "copy.csv")
                times["cp + fsync"].append(time.perf_counter() - t0)
                cpu["cp + fsync"].append(tree_cpu_s(os.getpid()) - c0)
                (work / "copy.csv").unlink()
                # the disk itself: as many bytes from memory, past the page cache (dd oflag=direct)
                subprocess.run(["sync"], check=True)
                c0, t0 = tree_cpu_s(os.getpid()), time.perf_counter()
                _direct_copy(work / "direct.bin", size)
                times["direct"].append(time.perf_counter() - t0)
                cpu["direct"].append(tree_cpu_s(os.getpid()) - c0)
                (work / "direct.bin").unlink()
                assert made < size < made + 1000  # the same text, and the header
                shutil_rm(work / "disk")
            out[workers] = {name: size / statistics.median(v) / 1e6 for name, v in times.items()}
            out[workers]["cpu_s_per_gb"] = {name: statistics.median(v) / (size / 1e9) for name, v in cpu.items()}
    out["bytes"] = size
    return out


def _text_length(task) -> int:
    """Bytes of a setpoint table's part, made as a table's task makes it, then dropped."""
    return sum(memoryview(rows).nbytes for rows in _part_rows(task, True))


def _direct_copy(path: Path, size: int) -> None:
    """Write ``size`` bytes (whole 8 MiB blocks and the rest rounded up to a page) to a new file
    past the page cache, then fsync it."""
    from vrbopt.outputs.files import DIRECT_ALIGN, aligned_buffer, pwrite_all

    block = aligned_buffer(8 << 20)
    block[:] = b"0" * len(block)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_DIRECT)
    try:
        at = 0
        while at < size:
            n = min(len(block), -(-(size - at) // DIRECT_ALIGN) * DIRECT_ALIGN)
            at = pwrite_all(fd, memoryview(block)[:n], at)
        os.fsync(fd)
    finally:
        os.close(fd)


def same_files(spec: Path, work: Path) -> dict:
    show = load_show(spec)
    digests = {}
    runs = [("1 process", Serial()), ("2 processes", LocalProcesses(2))]
    try:
        import distributed

        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None)
        client = distributed.Client(cluster)
        runs.append(("Dask LocalCluster", DaskCluster(client=client)))
    except ImportError:
        cluster = None
    for name, executor in runs:
        result = solve_show(show, executor=executor)
        write_outputs(result, work / name.replace(" ", "_"), timings=False, executor=executor)
        digests[name] = digest(work / name.replace(" ", "_"))
        executor.close()
    if cluster is not None:
        client.close()  # the client first: workers of a closed cluster complain about lost heartbeats
        cluster.close()
    first = next(iter(digests.values()))
    return {"runs": list(digests), "identical": all(d == first for d in digests.values())}


def dask_ratio(spec: Path, repeat: int) -> dict | None:
    """``solve_show`` of one spec with n = 1 and 2 local worker processes against a Dask
    LocalCluster of n workers x 1 thread (nanny processes, so the workers carry the
    MALLOC_TRIM_THRESHOLD_ Dask sets), the same cores, one process: the first (cold) run of each
    apart, then warm runs alternated; medians. None without the ``cluster`` extra."""
    try:
        import distributed
    except ImportError:
        return None
    show = load_show(spec)
    out = {}
    for n in (1, 2):
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, dashboard_address=None)
        client = distributed.Client(cluster)
        runs = {"local": LocalProcesses(n), "dask": DaskCluster(client=client)}
        times: dict[str, list[float]] = {k: [] for k in runs}
        for _ in range(repeat + 1):
            for name, executor in runs.items():
                t0 = time.perf_counter()
                solve_show(show, executor=executor)
                times[name].append(time.perf_counter() - t0)
        for executor in runs.values():
            executor.close()
        client.close()
        cluster.close()
        local, dask = (statistics.median(times[k][1:]) for k in ("local", "dask"))
        out[n] = {"local_cold_s": times["local"][0], "dask_cold_s": times["dask"][0], "local_s": local, "dask_s": dask,
                  "ratio": dask / local}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="leave out the 3-minute 1000-vehicle show")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="vrbopt-bench-"))
    for seconds in (20, 60, 180):
        make_problems.scale_show(work / f"hold_{seconds}.yaml", seconds, False, f"hold_{seconds}")
    report = {}

    r = report["per_sample"] = per_sample(work / "hold_20.yaml", args.repeat)
    print(f"sampling + flatness + checks, 1000 vehicles, {r['vehicle_samples']} vehicle-samples on one core (medians)")
    print(f"  today                                   {r['ours_per_s'] / 1e6:6.2f} M vehicle-samples/s   (target >= 2)")
    print(f"  xyz-axis jets and per-vehicle dicts     {r['baseline_per_s'] / 1e6:6.2f} M vehicle-samples/s   ratio {r['speedup']:.2f}x")

    r = report["tables"] = table_writing(ROOT / "problems" / "grid_100.yaml", work, args.repeat)
    print(f"setpoints.csv of grid_100, {r['rows']} rows (medians)")
    p = r["printing"]
    print(f"  printing evaluated rows, one core: compiled {p['compiled'] / 1e3:7.1f} k rows/s, Python's % "
          f"{p['python'] / 1e3:6.1f} k rows/s, ratio {p['compiled'] / p['python']:.1f}x")
    for name in ("1 process", "2 processes"):
        print(f"  evaluated and printed, {name:12s} {r[name]['rows_per_s'] / 1e3:7.1f} k rows/s   (target >= 500 k); "
              f"written to a file {r[name]['file_rows_per_s'] / 1e3:7.1f} k rows/s")

    r = report["disk"] = disk_speed(work / "hold_60.yaml", work, max(3, args.repeat // 2))
    print(f"setpoints.csv of the 1-minute hold, {r['bytes'] / 1e9:.2f} GB, against cp of it (medians, MB/s)")
    for workers in (1, 2):
        m = r[workers]
        print(f"  {workers} worker(s): text only {m['text only']:5.0f}, table {m['table']:5.0f}, published (manifest, "
              f"fsync) {m['published']:5.0f}; cp {m['cp']:5.0f}, cp + fsync {m['cp + fsync']:5.0f}; the disk "
              f"(direct) {m['direct']:5.0f}")
        c = m["cpu_s_per_gb"]
        print(f"    published / cp + fsync {m['published'] / m['cp + fsync']:.2f}, / text only "
              f"{m['published'] / m['text only']:.2f}; CPU s per GB: text only {c['text only']:.2f}, published "
              f"{c['published']:.2f}, cp + fsync {c['cp + fsync']:.2f}, direct {c['direct']:.2f}")

    report["memory"] = {}
    for fmt in ("csv", "parquet"):
        for seconds in (20, 60, 180):
            m = report["memory"][f"{fmt} {seconds}"] = run_cli(
                ["solve", str(work / f"hold_{seconds}.yaml"), "--out", str(work / f"out_hold_{seconds}"),
                 "--workers", "2", "--table-format", fmt])
            print(f"hold-only 1000 vehicles, {seconds:3d} s, {fmt:7s}, 2 workers: {m['wall_s']:6.1f} s, "
                  f"peak {m['peak_gb']:.2f} GB (process tree), exit {m['exit']}")
            shutil_rm(work / f"out_hold_{seconds}")
        # from 20 M checked vehicle-samples (40 s of this show at 500 Hz) the workers load the
        # compiled check grid (Numba and LLVM, about 130 MB a process): compare on the same path
        growth = report["memory"][f"{fmt} 180"]["peak_gb"] / report["memory"][f"{fmt} 60"]["peak_gb"] - 1.0
        print(f"  {fmt}: peak memory grows {100 * growth:.1f} % from 60 s to 3 minutes (target < 10 %; both with the "
              "compiled check grid, which the 20 s show does not load)")

    report["grid_100"] = {}
    for workers, fmt in ((1, "csv"), (2, "csv"), (2, "parquet")):
        key = f"{workers} {fmt}"
        m = report["grid_100"][key] = run_cli(["solve", "problems/grid_100.yaml", "--out", str(work / f"out_g100_{workers}_{fmt}"),
                                               "--workers", str(workers), "--table-format", fmt])
        print(f"grid_100 (100 vehicles, 48 s, 4 optimized transitions), {workers} worker(s), {fmt:7s}: {m['wall_s']:.1f} s, "
              f"peak {m['peak_gb']:.2f} GB, exit {m['exit']}   (target < 10 s, < 1 GB with 2)")
    same = digest(work / "out_g100_1_csv") == digest(work / "out_g100_2_csv")
    print(f"  files identical with 1 and 2 workers: {same}")
    report["grid_100"]["identical"] = same

    if not args.quick:
        report["show_1000"] = {}
        for fmt, rate, target in (("csv", "5", 60), ("parquet", None, 120), ("csv", None, 120)):
            key = fmt if rate is None else f"{fmt}_{rate}hz"
            m = report["show_1000"][key] = run_cli(["solve", "problems/show_1000.yaml", "--out", str(work / "out_1000"),
                                                    "--workers", "2", "--table-format", fmt]
                                                   + ([] if rate is None else ["--rate", rate]))
            at = "100 Hz" if rate is None else f"{rate} Hz"
            print(f"show_1000 (1000 vehicles, 3 minutes, 2 optimized transitions), {fmt} at {at}, 2 workers: "
                  f"{m['wall_s']:.1f} s, peak {m['peak_gb']:.2f} GB, exit {m['exit']}   (target < {target} s, < 2 GB)")
            print(f"  {m['first_line']}")
            shutil_rm(work / "out_1000")

    r = report["dask"] = dask_ratio(ROOT / "problems" / "grid_100.yaml", 3)
    if r is not None:
        print("grid_100 solved (no tables) with local worker processes against a Dask LocalCluster, same cores")
        for n, m in r.items():
            print(f"  {n} worker(s): local {m['local_s']:5.2f} s, Dask {m['dask_s']:5.2f} s warm (medians), ratio "
                  f"{m['ratio']:.2f}x (target <= 1.2); cold {m['local_cold_s']:.2f} / {m['dask_cold_s']:.2f} s")
    r = report["executors"] = same_files(ROOT / "problems" / "grid_25.yaml", work)
    print(f"grid_25 files with {', '.join(r['runs'])}: identical = {r['identical']}")
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    shutil_rm(work)
    return 0


def shutil_rm(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
