"""No vrbopt process outlives the command, whatever ends it (SIGTERM, SIGINT, kill -9, a lost
worker), and an interrupted run publishes nothing and leaves nothing but what the next run cleans.

These tests start real processes and wait for observable states (a process's children, its
signal mask, a staging folder) instead of sleeping a fixed time, so a loaded machine only makes
them slower."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import PROBLEMS, ROOT

from vrbopt import executor
from vrbopt.cli import main
from vrbopt.errors import ExecutionError
from vrbopt.executor import LocalProcesses, worker_count

pytestmark = pytest.mark.slow

#: Seconds any wait here may take before it counts as a failure (a loaded 2-core machine).
PATIENCE_S = 120.0


def start(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "vrbopt", *map(str, args)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    kids = [int(c) for c in f.read().split()]
                out += kids
                todo += kids
        except OSError:
            pass
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def wait_for(condition, what: str, patience: float = PATIENCE_S):
    deadline = time.monotonic() + patience
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"waited {patience:g} s for {what}")


def catches_sigterm(pid: int) -> bool:
    """Whether the process has installed a SIGTERM handler (vrbopt.entry does, first thing)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


def workers_of(proc, n: int = 2) -> list[int]:
    """The worker processes once at least ``n`` have started (the resource tracker not counted)."""
    def spawned():
        kids = [k for k in descendants(proc.pid) if "spawn_main" in _cmdline(k)]
        return kids if len(kids) >= n else None
    return wait_for(spawned, f"{n} worker processes")


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def staging(out):
    return [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.vrbopt-")]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
@pytest.mark.parametrize("when", ["pool starting", "pool running", "writing"])
def test_no_process_outlives_the_command(tmp_path, sig, when):
    out = tmp_path / "out"
    proc = start("solve", PROBLEMS / "grid_25.yaml", "--out", out, "--workers", "2")
    workers = workers_of(proc, 1 if when == "pool starting" else 2)
    if when == "pool running":
        time.sleep(0.5)
    elif when == "writing":
        wait_for(lambda: staging(out) or proc.poll() is not None, "the staging folder")
    everyone = descendants(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=PATIENCE_S)
    wait_for(lambda: not any(alive(p) for p in everyone + workers), "every worker and the resource tracker to end")
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    elif proc.returncode != 0:  # it may have finished first
        assert proc.returncode == 128 + sig, err
        assert err.decode().strip().splitlines()[-1] == "interrupted: nothing was published", err
        assert b"Traceback" not in err
        assert staging(out) == [] and not out.exists()
    # whatever a kill -9 left, the next run removes, and it publishes whole
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), "--workers", "1", "--force"]) == 0
    assert staging(out) == []


def test_sigint_during_the_imports_is_exit_130_without_a_traceback(tmp_path):
    """The handlers are in place before numpy loads: a Ctrl-C then ends like one during the work."""
    for _ in range(3):
        proc = start("solve", PROBLEMS / "two_vehicle.yaml", "--out", tmp_path / "out")
        wait_for(lambda p=proc: catches_sigterm(p.pid) or p.poll() is not None, "the signal handlers")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=PATIENCE_S)
        assert proc.returncode in (0, 130), err
        if proc.returncode == 130:
            assert err.decode().strip() == "interrupted: nothing was published", err
            assert not (tmp_path / "out").exists()


def _die(_task):  # a task that kills its own worker, as the kernel's OOM killer would
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_lost_local_worker_is_a_typed_error():
    with LocalProcesses(2) as pool, pytest.raises(ExecutionError, match="a local worker process died"):
        list(pool.map(_die, range(4)))


def test_a_lost_worker_ends_the_command_with_one_line(tmp_path, monkeypatch, capsys):
    def lost(*args, **kwargs):
        raise ExecutionError("a local worker process died during the run (killed by SIGKILL)")

    monkeypatch.setattr("vrbopt.cli.solve_show", lost)
    out = tmp_path / "out"
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("EXECUTION FAILED") and "nothing was published" in err[0]
    assert not out.exists()


def test_workers_are_capped_by_cores_and_memory(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(executor, "cores", lambda: 2)
    monkeypatch.setattr(executor, "available_memory", lambda: 64e9)
    assert worker_count(None) == (2, None)
    assert worker_count(1) == (1, None)
    n, why = worker_count(256)
    assert n == 2 and why == "--workers: 256 capped to 2 (2 cores)"
    monkeypatch.setattr(executor, "available_memory", lambda: 1.0e9)  # 0.75 GB for workers: 2 of 0.35 GB
    n, why = worker_count(None)
    assert n == 2
    monkeypatch.setattr(executor, "cores", lambda: 64)
    n, why = worker_count(64)
    assert n == 2 and "GB available" in why
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "o"), "--workers", "64"]) == 0
    assert "--workers: 64 capped to 2" in capsys.readouterr().err


def test_256_workers_asked_start_no_more_than_the_cores(tmp_path):
    proc = start("solve", PROBLEMS / "grid_25.yaml", "--out", tmp_path / "out", "--workers", "256")
    workers = workers_of(proc, 1)
    peak = len(workers)
    while proc.poll() is None:
        peak = max(peak, len([k for k in descendants(proc.pid) if "spawn_main" in _cmdline(k)]))
        time.sleep(0.05)
    _, err = proc.communicate()
    assert proc.returncode == 0, err
    assert peak <= executor.cores() and b"capped to" in err
