"""Runs per second of ``closedchain sweep`` (issue 11), side by side in one process.

A 100-run S2 (``torque``) sweep, two kinds of axis:

- ``input.torques[0]``: 100 values on one robot (every run reuses the closed loop);
- ``robot.tcp_mass``: 100 robots (every run builds its closed loop: the algorithm at
  home, the feedback; the compiled library is the same for all values);

each on a local cluster of 1 and of 2 worker processes (the wall time of the whole
``run_sweep`` call, the cluster's start included) and on a running cluster of a
scheduler and two separately started workers on 127.0.0.1 (twice: the second pass
finds the workers' closed loops built).  Against it, one warm ``simulate`` of the same
run in this process, and one with a robot it has not seen.

    PYTHONPATH=src .venv/bin/python benchmarks/sweep_rate.py      # ~2 min
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import closedchain as cc
from closedchain.study import run_sweep, sweep_from_dict

AXES = {"input.torques[0]": [0.1, 0.5], "robot.tcp_mass": [0.3, 0.9]}


def _sweep(path: str):
    lo, hi = AXES[path]
    return sweep_from_dict({"scenario": "torque",
                            "axis": [{"path": path, "range": [lo, hi], "n": 100}]})


def _single() -> tuple[float, float]:
    """One warm simulate (best of 20) and one of a robot new to this process (mean of 10)."""
    cc.simulate("torque")
    warm = min(_timed(lambda: cc.simulate("torque")) for _ in range(20))
    masses = np.linspace(1.1, 1.2, 10)
    new = float(np.mean([_timed(lambda m=m: cc.simulate(
        "torque", cc.default_parameters().with_changes(tcp_mass=float(m)))) for m in masses]))
    return warm, new


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _cluster(tmp: Path) -> tuple[str, list[subprocess.Popen]]:
    env = {**os.environ, "PYTHONPATH": str(Path(cc.__file__).resolve().parents[1])}
    sched = tmp / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
                               str(sched), "--no-dashboard"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.time() + 60
    while not sched.exists() and time.time() < deadline:
        time.sleep(0.1)
    address = json.loads(sched.read_text())["address"]
    for _ in range(2):
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
             "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from distributed import Client

    with Client(address, timeout="60s") as client:
        client.wait_for_workers(2, timeout=60)
    return address, procs


def main() -> None:
    warm, new = _single()
    print(f"single simulate of S2 (dt 1e-3), this process: warm {warm * 1e3:.2f} ms, "
          f"a robot not seen before {new * 1e3:.1f} ms")
    lines = ["| axis | where | runs/s | ms per run |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        address, procs = _cluster(tmp)
        try:
            for path in AXES:
                cases = [("local, 1 worker", {"workers": 1}),
                         ("local, 2 workers", {"workers": 2}),
                         ("cluster of 2, pass 1", {"scheduler": address}),
                         ("cluster of 2, pass 2", {"scheduler": address})]
                for k, (label, opts) in enumerate(cases):
                    out = tmp / f"{path}-{k}"
                    t0 = time.perf_counter()
                    res = run_sweep(_sweep(path), out, **opts)
                    wall = time.perf_counter() - t0
                    assert res.ok == 100, res.summary_line()
                    line = (f"| `{path}` | {label} | {100 / wall:.0f} | "
                            f"{wall * 10:.1f} |")
                    print(line, flush=True)
                    lines.append(line)
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in procs:
                p.wait(timeout=30)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
