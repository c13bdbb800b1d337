"""Every way a Dask cluster can fail ends with one line, the stated exit code (2 before the work, 1
during it), within its deadline, and nothing published: a silent peer, a peer of another protocol,
unsupported addresses, a scheduler without workers, a worker that cannot import vrbopt, and a
worker or the scheduler lost during the run. Real schedulers and workers run on loopback."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import PROBLEMS, ROOT

from vrbopt import executor
from vrbopt.cli import main

pytestmark = pytest.mark.slow
distributed = pytest.importorskip("distributed")

SPEC = PROBLEMS / "grid_25.yaml"


@pytest.fixture
def quick(monkeypatch):
    """Deadlines of seconds instead of the defaults' tens (the behaviour is the same)."""
    monkeypatch.setattr(executor, "DASK_CONNECT_S", 2.0)
    monkeypatch.setattr(executor, "DASK_FIRST_WORKER_S", 5.0)
    monkeypatch.setattr(executor, "DASK_NO_WORKER_S", 3.0)


def run(tmp_path, address, *extra):
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = main(["solve", str(SPEC), "--out", str(out), "--scheduler", address, *extra])
    return code, time.monotonic() - t0, out


def one_line(capsys) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert "Traceback" not in "\n".join(err), err
    return err[-1]


class Peer:
    """A TCP server on loopback that accepts and then stays silent, or answers with ``greeting``."""

    def __init__(self, greeting: bytes | None = None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.greeting, self.conns, self.stop = greeting, [], False
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    @property
    def address(self) -> str:
        return f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self):
        while not self.stop:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(conn)
            if self.greeting:
                conn.sendall(self.greeting)

    def close(self):
        self.stop = True
        self.thread.join()
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("greeting, message", [
    (None, "sent no Dask greeting"),
    (b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello", "does not speak Dask's protocol"),
    (b"\xff" * 64, "does not speak Dask's protocol"),
])
def test_a_peer_that_is_not_a_scheduler(tmp_path, capsys, quick, greeting, message):
    peer = Peer(greeting)
    try:
        code, elapsed, out = run(tmp_path, peer.address)
    finally:
        peer.close()
    assert code == 2 and message in one_line(capsys) and not out.exists()
    assert elapsed < 2.0 + 10.0


@pytest.mark.parametrize("address, message", [
    ("ucx://127.0.0.1:8786", "ucx:// protocol is not supported"),
    ("tls://127.0.0.1:8786", "tls:// protocol is not supported"),
    ("tcp://127.0.0.1:notaport", "not a HOST:PORT address"),
    ("tcp://127.0.0.1:1", "cannot reach the scheduler"),
])
def test_unsupported_or_unreachable_addresses(tmp_path, capsys, quick, address, message):
    code, elapsed, out = run(tmp_path, address)
    assert code == 2 and message in one_line(capsys) and elapsed < 10.0 and not out.exists()


def test_workers_with_a_scheduler_is_refused(tmp_path, capsys):
    code, _, _ = run(tmp_path, "tcp://127.0.0.1:1", "--workers", "2")
    assert code == 2 and "not used with --scheduler" in one_line(capsys)


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture
def scheduler(tmp_path):
    """A real scheduler on loopback: (address, process)."""
    info = tmp_path / "scheduler.json"
    proc = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                             "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not info.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.2)
    address = json.loads(info.read_text())["address"]
    yield address, proc
    proc.kill()
    proc.wait()


def start_worker(address, tmp_path, preload=None):
    cmd = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
           "--no-dashboard"]
    if preload:
        cmd += ["--preload", str(preload)]
    return subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_workers(address, n):
    client = distributed.Client(address, timeout="30s")
    try:
        client.wait_for_workers(n, timeout=120)
    finally:
        client.close()


def test_a_scheduler_without_workers(tmp_path, capsys, quick, scheduler):
    code, elapsed, out = run(tmp_path, scheduler[0])
    assert code == 2 and "no worker joined the scheduler within 5 s" in one_line(capsys)
    assert elapsed < 5.0 + 15.0 and not out.exists()


def test_a_worker_that_cannot_import_vrbopt(tmp_path, capsys, quick, scheduler):
    hide = tmp_path / "hide_vrbopt.py"
    hide.write_text("import sys\nsys.modules['vrbopt'] = None\n")
    worker = start_worker(scheduler[0], tmp_path, preload=hide)
    try:
        wait_workers(scheduler[0], 1)
        code, _, out = run(tmp_path, scheduler[0])
    finally:
        worker.kill()
        worker.wait()
    line = one_line(capsys)
    assert code == 2 and "cannot import vrbopt" in line and "this command runs vrbopt" in line and not out.exists()


@pytest.mark.parametrize("lost", ["worker", "scheduler"])
def test_losing_the_cluster_during_the_run(tmp_path, capsys, quick, scheduler, monkeypatch, lost):
    worker = start_worker(scheduler[0], tmp_path)
    victim = worker if lost == "worker" else scheduler[1]
    real = executor.DaskCluster._result

    def kill_first(self, future):  # the cluster is lost once the run's first task is on it
        if victim.poll() is None:
            victim.send_signal(signal.SIGKILL)
            victim.wait()
        return real(self, future)

    monkeypatch.setattr(executor.DaskCluster, "_result", kill_first)
    out = tmp_path / "out"
    out.mkdir()  # an earlier result is kept
    try:
        wait_workers(scheduler[0], 1)
        code, elapsed, _ = run(tmp_path, scheduler[0], "--force")
    finally:
        worker.kill()
        worker.wait()
    line = one_line(capsys)
    assert code == 1 and line.startswith("EXECUTION FAILED") and "nothing was published" in line, line
    assert elapsed < 60.0 and out.is_dir() and not list(out.iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
