"""Runs per second of ``closedchain sweep`` (issue 11), side by side in one process.

A 100-run S2 (``torque``) sweep, two kinds of axis:

- ``input.torques[0]``: 100 values on one robot (every run reuses the closed loop);
- ``robot.tcp_mass``: 100 robots (every run builds its closed loop: the algorithm at
  home, the feedback; the compiled library is the same for all values);

each on a local cluster of 1 and of 2 worker processes (the wall time of the whole
``run_sweep`` call, the cluster's start included) and on a running cluster of a
scheduler and two separately started workers on 127.0.0.1 (twice: the second pass
finds the workers' closed loops built; then 1000 runs, where the fixed costs of a
sweep -- the tables, the figure -- are spread thin).  Against it, one warm ``simulate`` of the same
run in this process, and one with a robot it has not seen.

    PYTHONPATH=src .venv/bin/python benchmarks/sweep_rate.py      # ~1 min
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

import closedchain as cc
from closedchain.study import run_sweep, sweep_from_dict
from closedchain.study.cluster import loopback_cluster

AXES = {"input.torques[0]": [0.1, 0.5], "robot.tcp_mass": [0.3, 0.9]}


def _sweep(path: str, n: int = 100):
    lo, hi = AXES[path]
    return sweep_from_dict({"scenario": "torque",
                            "axis": [{"path": path, "range": [lo, hi], "n": n}]})


def _single() -> tuple[float, float, float]:
    """One warm simulate (best of 20), the same with the peak force read (what a row
    needs), and one of a robot new to this process (mean of 10)."""
    cc.simulate("torque")
    warm = min(_timed(lambda: cc.simulate("torque")) for _ in range(20))
    with_f = min(_timed(lambda: np.max(np.abs(cc.simulate("torque").F))) for _ in range(20))
    masses = np.linspace(1.1, 1.2, 10)
    new = float(np.mean([_timed(lambda m=m: cc.simulate(
        "torque", cc.default_parameters().with_changes(tcp_mass=float(m)))) for m in masses]))
    return warm, with_f, new


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _wall(path: str, n: int, out: Path, opts: dict) -> float:
    t0 = time.perf_counter()
    res = run_sweep(_sweep(path, n), out, **opts)
    wall = time.perf_counter() - t0
    assert res.ok == n, res.summary_line()
    return wall


def main() -> None:
    warm, with_f, new = _single()
    print(f"single simulate of S2 (dt 1e-3) in this process: warm {warm * 1e3:.2f} ms "
          f"({with_f * 1e3:.2f} ms with max |F| read), a robot not seen before "
          f"{new * 1e3:.1f} ms")
    lines = ["| axis | where | wall s | runs/s | worker ms per run |",
             "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp_s, loopback_cluster(2) as address:
        tmp = Path(tmp_s)
        starts = {n: _wall("input.torques[0]", 1, tmp / f"start-{n}", {"workers": n})
                  for n in (1, 2)}
        print("a 1-run sweep (a local cluster's start, the first run): "
              + ", ".join(f"{n} worker(s) {t:.2f} s" for n, t in starts.items()))
        for path in AXES:
            cases = [("local, 1 worker", {"workers": 1}, 1),
                     ("local, 2 workers", {"workers": 2}, 2),
                     ("cluster of 2, pass 1", {"scheduler": address}, 2),
                     ("cluster of 2, pass 2", {"scheduler": address}, 2),
                     ("cluster of 2, 1000 runs", {"scheduler": address}, 2)]
            for k, (label, opts, slots) in enumerate(cases):
                n = 1000 if "1000" in label else 100
                wall = _wall(path, n, tmp / f"{path}-{k}", opts)
                line = (f"| `{path}` | {label} | {wall:.2f} | {n / wall:.0f} | "
                        f"{slots * wall / n * 1e3:.1f} |")
                print(line, flush=True)
                lines.append(line)
    print("\n".join(lines))
    print("(worker ms per run: workers x wall / runs, all costs included; against the "
          "single simulate above it is the overhead of a run in a sweep)")


if __name__ == "__main__":
    main()
