"""closedchain sweep (issue 11): rows equal to the single runs, failures isolated,
resumption, and a real dask.distributed cluster (a scheduler and two workers on
127.0.0.1, started and stopped here, bounded in time)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import closedchain as cc
from closedchain.cli import main
from closedchain.errors import ScenarioError
from closedchain.sweep import load_sweep, run_sweep

SWEEP = """[sweep]
scenario = "torque"
[[sweep.axis]]
path = "input.torques[0]"
values = [0.2, {t2}]
[[sweep.axis]]
path = "robot.tcp_mass"
values = [0.5, 0.8]
"""


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _single(torque: float, tcp_mass: float) -> float:
    import dataclasses

    from closedchain.simulation.scenario import S2

    params = cc.default_parameters().with_changes(tcp_mass=tcp_mass)
    sc = dataclasses.replace(S2, torques=(torque, *S2.torques[1:]))
    return float(np.max(np.abs(cc.simulate(sc, params, dt=0.01).F)))


def test_a_local_sweep_equals_the_single_runs_and_resumes(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2=0.4))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "2",
                 "--dt", "0.01"]) == 0
    rows = _rows(tmp_path / "o" / "runs.csv")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        want = _single(float(r["input.torques[0]"]), float(r["robot.tcp_mass"]))
        assert float(r["max_abs_F"]) == pytest.approx(want, rel=1e-9)
    assert "4 of 4 runs ok" in capsys.readouterr().out
    assert (tmp_path / "o" / "sweep.png").stat().st_size > 1000
    import json

    summary = json.loads((tmp_path / "o" / "runs" / "0" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["n_samples"] == 61
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--dt", "0.01"]) == 0
    assert "4 from an earlier sweep" in capsys.readouterr().out


def test_a_bad_value_fails_its_rows_only(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2="1e300"))  # a torque no run can take
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--dt", "0.05"]) == 3
    rows = _rows(tmp_path / "o" / "runs.csv")
    bad = [r for r in rows if r["status"] != "ok"]
    assert len(bad) == 2 and all(r["message"] for r in bad)
    assert all(float(r["input.torques[0]"]) == 1e300 for r in bad)
    assert "2 of 4 runs ok, 2 failed" in capsys.readouterr().out


def test_a_path_that_does_not_exist_is_refused_before_any_run(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2=0.4).replace("robot.tcp_mass", "robot.tcp_mas"))
    with pytest.raises(ScenarioError, match="did you mean 'tcp_mass'"):
        load_sweep(spec)


def test_a_sweep_on_a_two_worker_cluster(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(cc.__file__).resolve().parents[1])}
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", "0",
                               "--scheduler-file", str(sched_file), "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        import json

        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers",
                 "1", "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        spec = tmp_path / "s.toml"
        spec.write_text(SWEEP.format(t2=0.4).replace("values = [0.5, 0.8]",
                                                     "values = [0.5, 0.6, 0.7, 0.8]"))
        rows = run_sweep(load_sweep(spec), tmp_path / "o", scheduler=address, dt=0.01)
        assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
        assert len({r["worker"] for r in rows}) == 2  # both workers ran some
        r = rows[0]
        assert r["max_abs_F"] == pytest.approx(_single(0.2, 0.5), rel=1e-9)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_random_sweep_draws_reproducibly_from_the_axes(tmp_path):
    spec = tmp_path / "r.toml"
    spec.write_text(SWEEP.format(t2=0.4).replace('scenario = "torque"',
                                                 'scenario = "torque"\nmode = "random"\n'
                                                 "samples = 6\nseed = 3"))
    sweep = load_sweep(spec)
    plan = sweep.runs()
    assert len(plan) == 6 and plan == load_sweep(spec).runs()  # the seed fixes the draws
    assert {p["input.torques[0]"] for p in plan} <= {0.2, 0.4}
    assert {p["robot.tcp_mass"] for p in plan} <= {0.5, 0.8}
    bad = tmp_path / "b.toml"
    bad.write_text(spec.read_text().replace("samples = 6", "samples = 0"))
    with pytest.raises(ScenarioError, match="sweep.samples"):
        load_sweep(bad)
