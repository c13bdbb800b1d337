"""Faults while writing: a result folder holds the complete previous result or the complete new
one, whatever happens (kill -9, SIGINT, a full disk, a concurrent run), and every output-path
problem is a named error (exit 2) with nothing written."""

import errno
import os
import random
import signal
import subprocess
import sys
import time

import pytest
import yaml
from conftest import PROBLEMS, ROOT

from vrbopt.cli import main
from vrbopt.outputs.files import verify_folder

SPEC = PROBLEMS / "two_vehicle.yaml"


def vrbopt(*args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "vrbopt", *map(str, args)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, **kw)


@pytest.fixture(scope="module")
def two_results(tmp_path_factory):
    """An older complete result (another spec) and the new one, to recognise either."""
    base = tmp_path_factory.mktemp("faults")
    other = yaml.safe_load(SPEC.read_text())
    other["name"] = "older_run"
    other_spec = base / "older.yaml"
    other_spec.write_text(yaml.safe_dump(other))
    assert main(["solve", str(other_spec), "--out", str(base / "old"), "--no-timings"]) == 0
    assert main(["solve", str(SPEC), "--out", str(base / "new"), "--no-timings"]) == 0
    return other_spec, (base / "old" / "plan.json").read_bytes(), (base / "new" / "plan.json").read_bytes()


def no_leftovers(out):
    """Whatever a run left beside its output folder (staging areas, locks): nothing, ever."""
    return [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


@pytest.mark.parametrize("case", ["existing file", "parent is a file", "under /proc", "empty"])
def test_output_path_problems_are_named_and_nothing_is_written(case, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = {"existing file": tmp_path / "file", "parent is a file": tmp_path / "file" / "out",
           "under /proc": "/proc/vrbopt-out", "empty": ""}[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(["solve", str(SPEC), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "--out" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.slow
def test_kill_9_at_random_points_never_leaves_a_mixed_folder(two_results, tmp_path):
    older_spec, old_plan, new_plan = two_results
    rng = random.Random(1)
    outcomes = {"old": 0, "new": 0}
    for trial in range(8):
        out = tmp_path / f"out{trial}"
        assert main(["solve", str(older_spec), "--out", str(out), "--no-timings"]) == 0
        proc = vrbopt("solve", SPEC, "--out", out, "--no-timings")
        time.sleep(rng.uniform(0.3, 3.0))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert verify_folder(out) == [], trial
        plan = (out / "plan.json").read_bytes()
        assert plan in (old_plan, new_plan)
        outcomes["old" if plan == old_plan else "new"] += 1
        # the next run cleans what the killed one left beside the folder, and publishes whole
        assert main(["solve", str(SPEC), "--out", str(out), "--no-timings"]) == 0
        assert verify_folder(out) == [] and no_leftovers(out) == []


@pytest.mark.slow
def test_kill_9_during_an_export(tmp_path):
    rng = random.Random(2)
    for trial in range(3):
        out = tmp_path / f"cf{trial}"
        proc = vrbopt("export", SPEC, "--format", "crazyflie", "--out", out)
        time.sleep(rng.uniform(0.5, 3.0))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert not out.exists() or verify_folder(out) == []


@pytest.mark.slow
def test_two_runs_into_one_folder_one_wins_whole(tmp_path):
    out = tmp_path / "out"
    procs = [vrbopt("solve", SPEC, "--out", out) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read().decode()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, err in results:
        if code == 2:
            assert "another vrbopt run is writing" in err
    assert verify_folder(out) == []


def test_a_full_disk_keeps_the_previous_result(two_results, tmp_path, monkeypatch, capsys):
    older_spec, old_plan, _ = two_results
    out = tmp_path / "out"
    assert main(["solve", str(older_spec), "--out", str(out), "--no-timings"]) == 0
    import vrbopt.outputs.tables as tables

    real = tables.write_atomic
    written = []

    def fill_up(path, data):
        if written:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        written.append(path)
        return real(path, data)

    monkeypatch.setattr(tables, "write_atomic", fill_up)
    code = main(["solve", str(SPEC), "--out", str(out), "--no-timings"])
    err = capsys.readouterr().err
    assert code == 2 and "No space left on device" in err and "previous content" in err
    assert verify_folder(out) == [] and (out / "plan.json").read_bytes() == old_plan
    assert no_leftovers(out) == []


def test_too_little_free_space_is_refused_before_solving(tmp_path, monkeypatch, capsys):
    """The setpoint table's size is estimated up front against the free space where it goes."""
    import shutil

    import vrbopt.outputs.files as files

    real = shutil.disk_usage
    monkeypatch.setattr(files.shutil, "disk_usage", lambda p: real(p)._replace(free=100_000))
    out = tmp_path / "out"
    code = main(["solve", str(SPEC), "--out", str(out)])
    err = capsys.readouterr().err
    rows = 2 * 1201  # two_vehicle: 12 s at 100 Hz
    assert code == 2 and "--out" in err and "GB are free there" in err, err
    assert f"about {rows * 500 / 1e9:.3g} GB" in err
    assert not out.exists() and no_leftovers(out) == []


def test_a_closed_pipe_ends_quietly(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    cmd = f"{sys.executable} -m vrbopt solve {SPEC} --out {tmp_path / 'out'} | head -c 1"
    done = subprocess.run(cmd, shell=True, env=env, capture_output=True, text=True, timeout=120)
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_a_signal_interrupts_a_long_native_call_at_once():
    """interruptible(): the call blocks (without the GIL, as SciPy's assignment of 10,000 vehicles
    does for minutes) until an event that is only set afterwards; SIGTERM sent while it blocks
    raises Interrupted in the main thread, so the command unwinds instead of waiting for the call."""
    import threading

    from vrbopt.signals import Interrupted, install_handlers, interruptible

    started, release, seen_inside = threading.Event(), threading.Event(), []

    def blocked():
        started.set()
        try:
            release.wait()  # in the main thread (no helper) the signal would be raised right here
        except BaseException as exc:
            seen_inside.append(exc)
            raise
        return "returned"

    def send():
        started.wait()
        os.kill(os.getpid(), signal.SIGTERM)

    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    install_handlers()
    try:
        threading.Thread(target=send, daemon=True).start()
        with pytest.raises(Interrupted) as caught:
            interruptible(blocked)
        assert caught.value.signum == signal.SIGTERM and not release.is_set() and not seen_inside
    finally:
        release.set()
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])
    assert interruptible(lambda a, b: a + b, 2, 3) == 5
    with pytest.raises(ZeroDivisionError):
        interruptible(lambda: 1 / 0)


def test_a_large_assignment_in_the_helper_thread_is_the_same_assignment():
    """1200 vehicles (above INTERRUPTIBLE_N): the slots are SciPy's minimum-cost assignment of
    the same cost matrix, computed directly here."""
    import numpy as np
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    from vrbopt.formation import INTERRUPTIBLE_N, assign_slots

    rng = np.random.default_rng(3)
    n = INTERRUPTIBLE_N + 200
    current, goal = rng.uniform(-10, 10, (n, 3)), rng.uniform(-10, 10, (n, 3))
    slot = assign_slots(current, goal)
    cost = cdist(current, goal, "sqeuclidean")
    rows, cols = linear_sum_assignment(cost)
    assert sorted(slot.tolist()) == list(range(n))
    assert cost[np.arange(n), slot].sum() == pytest.approx(cost[rows, cols].sum(), rel=1e-12)
