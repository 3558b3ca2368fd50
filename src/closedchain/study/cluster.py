"""A Dask cluster of separate processes on this machine, bound to 127.0.0.1: a scheduler
and worker processes started with Dask's own command lines, as on a real cluster (for
trying ``--scheduler``, the tests and the benchmarks)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

LOOPBACK = "127.0.0.1"


@contextmanager
def loopback_cluster(n_workers: int = 2, *, timeout: float = 60.0,
                     worker_path: Sequence[str] = ()) -> Iterator[str]:
    """Start ``dask scheduler`` and ``n_workers`` ``dask worker`` processes (one thread
    each), every socket on 127.0.0.1 (the HTTP servers too); yield the scheduler's
    address once all workers are connected; stop them all on exit (terminate, the
    workers first, then kill what is left after ``timeout``).  ``worker_path``: folders
    put first on the workers' ``PYTHONPATH`` (before this closedchain)."""
    from distributed import Client

    src = str(Path(__file__).resolve().parents[2])

    def env_with(*first: str) -> dict[str, str]:
        path = (*first, src, os.environ.get("PYTHONPATH", ""))
        return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path if p)}

    env, worker_env = env_with(), env_with(*worker_path)
    http = ["--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0"]
    procs: list[subprocess.Popen[bytes]] = []
    with tempfile.TemporaryDirectory() as tmp:
        sched_file = Path(tmp) / "scheduler.json"
        try:
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", LOOPBACK,
                 "--port", "0", "--scheduler-file", str(sched_file), *http],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            deadline = time.monotonic() + timeout
            while not sched_file.exists():
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    raise RuntimeError("the Dask scheduler did not start")
                time.sleep(0.1)
            address = json.loads(sched_file.read_text())["address"]
            for _ in range(n_workers):
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "distributed.cli.dask_worker", address,
                     "--nworkers", "1", "--nthreads", "1", "--host", LOOPBACK, *http],
                    env=worker_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            with Client(address, timeout=f"{timeout}s") as client:
                client.wait_for_workers(n_workers, timeout=timeout)
            yield address
        finally:  # the workers first (they say goodbye to the scheduler), then it
            _stop(procs[1:], timeout)
            _stop(procs[:1], timeout)


def _stop(procs: list[subprocess.Popen[bytes]], timeout: float) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
