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
from closedchain.study import load_sweep, run_sweep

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
    dry = ["sweep", str(spec), "--out", str(tmp_path / "o"), "--dt", "0.01", "--dry-run"]
    assert main(dry) == 0
    assert "4 runs (2 x 2) of scenario 'torque'; 0 already" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()  # a dry run runs and writes nothing
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "2",
                 "--dt", "0.01"]) == 0
    rows = _rows(tmp_path / "o" / "runs.csv")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        want = _single(float(r["input.torques[0]"]), float(r["robot.tcp_mass"]))
        assert float(r["max_abs_F"]) == pytest.approx(want, rel=1e-9)
    assert "4 of 4 runs ok" in capsys.readouterr().out
    assert (tmp_path / "o" / "sweep.png").stat().st_size > 1000
    # the last row against the `closedchain simulate` it stands for, through files
    import dataclasses

    from closedchain.simulation.scenario import S2, dumps_scenario

    last = rows[-1]
    t0, m = float(last["input.torques[0]"]), float(last["robot.tcp_mass"])
    (tmp_path / "sc.toml").write_text(dumps_scenario(dataclasses.replace(
        S2, torques=(t0, *S2.torques[1:]))))
    cc.save_parameters(cc.default_parameters().with_changes(tcp_mass=m), tmp_path / "p.toml")
    assert main(["simulate", str(tmp_path / "sc.toml"), "--params", str(tmp_path / "p.toml"),
                 "--out", str(tmp_path / "single"), "--dt", "0.01", "--no-progress"]) == 0
    traj = np.genfromtxt(tmp_path / "single" / "trajectory.csv", delimiter=",", names=True)
    forces = np.column_stack([traj[n] for n in ("F1x", "F1y", "F2x", "F2y")])
    assert float(last["max_abs_F"]) == pytest.approx(float(np.max(np.abs(forces))), rel=1e-9)
    capsys.readouterr()
    import json

    summary = json.loads((tmp_path / "o" / "runs" / "0" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["n_samples"] == 61
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--dt", "0.01"]) == 0
    assert "4 from an earlier sweep" in capsys.readouterr().out
    assert main(dry) == 0
    assert "4 already in" in capsys.readouterr().out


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
    """A scheduler and two worker processes started with Dask's command lines, every
    socket on 127.0.0.1, stopped at the end (``loopback_cluster``)."""
    from closedchain.study.cluster import loopback_cluster

    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2=0.4))  # the 2 x 2 of the torque scenario
    with loopback_cluster(2, timeout=60) as address:
        assert address.startswith("tcp://127.0.0.1:")
        rows = run_sweep(load_sweep(spec), tmp_path / "o", scheduler=address, dt=0.01).rows
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert len({r["worker"] for r in rows}) == 2  # both workers ran some
    for r in rows:
        want = _single(r["input.torques[0]"], r["robot.tcp_mass"])
        assert r["max_abs_F"] == pytest.approx(want, rel=1e-9)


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


def test_ctrl_c_cancels_cleanly_keeps_the_finished_rows_and_a_rerun_goes_on(tmp_path, capsys):
    import json
    import signal

    spec = tmp_path / "s.toml"
    # 120 runs of S3 (4 s of motion each, ~10 ms of work here): the sweep is still in its
    # third chunk, of some 60 runs, when the signal comes right after the second
    spec.write_text('[sweep]\nscenario = "paper"\n[[sweep.axis]]\npath = '
                    '"start.tcp_offset[0]"\nrange = [-0.07, -0.05]\nn = 40\n'
                    '[[sweep.axis]]\npath = "robot.tcp_mass"\nvalues = [0.5, 0.6, 0.7]\n')
    out = tmp_path / "o"
    # its own process group, like a shell job: the SIGINT reaches the workers too
    proc = subprocess.Popen([sys.executable, "-m", "closedchain.cli", "sweep", str(spec),
                             "--out", str(out), "--workers", "1", "--dt", "0.05"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        while not (out / "runs" / "1" / "summary.json").exists() and time.time() < deadline:
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("closedchain: sweep interrupted by SIGINT")
    rows = _rows(out / "runs.csv")
    assert 2 <= len(rows) < 120 and all(r["status"] == "ok" for r in rows)
    assert json.loads((out / "sweep.json").read_text())["interrupted"] == "SIGINT"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--dt", "0.05"]) == 0
    assert f"120 of 120 runs ok ({len(rows)} from an earlier sweep)" in capsys.readouterr().out
    again = _rows(out / "runs.csv")
    assert [r["run"] for r in again] == [str(i) for i in range(120)]
    assert again[: len(rows)] == rows  # the kept rows as they were


def test_python_sweep_parquet_and_kept_trajectories_equal_the_single_runs(tmp_path):
    import dataclasses

    import pyarrow.parquet as pq

    from closedchain.simulation.scenario import S2

    sc = dataclasses.replace(S2, duration=0.3)
    params = cc.default_parameters().with_changes(tcp_mass=0.7)
    table = {"scenario": sc, "params": params, "plot": "max_abs_tau",
             "axis": [{"path": "input.torques[1]", "values": [-0.1, 0.15]}]}
    res = cc.sweep(table, tmp_path / "o", workers=1, dt=0.01, keep_trajectories=True)
    assert (res.ok, res.failed, len(res.rows)) == (2, 0, 2)
    for row in res.rows:
        single = cc.simulate(dataclasses.replace(sc, torques=(sc.torques[0],
                                                              row["input.torques[1]"],
                                                              *sc.torques[2:])),
                             params, dt=0.01)
        kept = np.genfromtxt(tmp_path / "o" / "runs" / str(row["run"]) / "trajectory.csv",
                             delimiter=",", names=True)
        forces = np.column_stack([kept[n] for n in ("F1x", "F1y", "F2x", "F2y")])  # robot.md
        assert np.allclose(forces, single.F, rtol=1e-9, atol=1e-12)
        assert row["max_abs_F"] == pytest.approx(float(np.max(np.abs(single.F))), rel=1e-9)
        assert 0 < row["min_health"] <= 1
        assert row["min_health"] == pytest.approx(float(np.min(single.health)), rel=1e-9)
    parquet = pq.read_table(tmp_path / "o" / "runs.parquet").to_pydict()
    csv_rows = _rows(tmp_path / "o" / "runs.csv")
    assert parquet["run"] == [0, 1] and parquet["input.torques[1]"] == [-0.1, 0.15]
    for key in ("max_abs_F", "max_abs_tau", "max_constraint_residual"):
        assert parquet[key] == [float(r[key]) for r in csv_rows]
    assert parquet["max_tracking_error"] == [None, None]  # torque inputs: nothing tracked
    assert np.array_equal(res.column("max_abs_F"), parquet["max_abs_F"])
    with pytest.raises(ScenarioError, match="holds the results of another sweep"):
        cc.sweep(table, tmp_path / "o", workers=1, dt=0.02)  # another dt, same folder


def test_a_random_sweep_runs_the_drawn_values(tmp_path):
    spec = tmp_path / "r.toml"
    spec.write_text(SWEEP.format(t2=0.4).replace(
        'scenario = "torque"', 'scenario = "torque"\nmode = "random"\nsamples = 3\nseed = 7'))
    res = run_sweep(load_sweep(spec), tmp_path / "o", workers=1, dt=0.01)
    plan = load_sweep(spec).runs()
    assert [(r["input.torques[0]"], r["robot.tcp_mass"]) for r in res.rows] == [
        (p["input.torques[0]"], p["robot.tcp_mass"]) for p in plan]
    for r in res.rows:
        assert r["max_abs_F"] == pytest.approx(_single(r["input.torques[0]"],
                                                       r["robot.tcp_mass"]), rel=1e-9)


def test_the_heat_map_cells_hold_their_runs():
    from closedchain.study.figure import _grid
    from closedchain.study.plan import Axis, Sweep

    axes = (Axis("a", (1.0, 2.0, 3.0)), Axis("b", (10, 20)), Axis("c", ("x", "y")))
    sweep = Sweep({}, {}, axes)
    plan = sweep.runs()
    val = {i: 100 * p["a"] + p["b"] + (0.5 if p["c"] == "y" else 0.0)
           for i, p in enumerate(plan)}
    z = _grid(axes[0], axes[1], plan, val, {"c": "y"})
    assert z.shape == (2, 3)
    assert np.array_equal(z, [[110.5, 210.5, 310.5], [120.5, 220.5, 320.5]])


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path, monkeypatch, capsys):
    import socket

    from closedchain.study import execute

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(execute, "SCHEDULER_TIMEOUT_S", 2.0)
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2=0.4))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"),
                 "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler reached" in err
    assert "Traceback" not in err
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "2",
                 "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    assert "give one of the two" in capsys.readouterr().err


def test_chunks_cover_every_run_once_and_grow_with_fast_runs():
    from closedchain.study.execute import MAX_CHUNK, TASK_S, _Chunks

    todo = list(range(5, 1005))
    chunks = _Chunks(todo, slots=2)
    first = [chunks.next(), chunks.next()]
    assert first == [[5], [6]]  # single runs until one has been timed
    chunks.measured(100.0, 1, "w1")  # a worker's first chunk (its build): not counted
    assert chunks.run_s is None
    chunks.measured(TASK_S / 10, 1, "w1")  # a run takes a tenth of a task's target
    got = first + [c for c in iter(chunks.next, [])]
    assert [i for c in got for i in c] == todo
    assert max(map(len, got)) <= MAX_CHUNK and len(got[2]) == 10
    slow = _Chunks(list(range(50)), slots=4)
    slow.next()
    slow.measured(3 * TASK_S, 1)
    slow.measured(3 * TASK_S, 1)  # runs longer than a task's target: one per task
    assert {len(c) for c in iter(slow.next, [])} == {1}


def test_a_grown_grid_reuses_the_runs_it_has_and_renumbers_their_folders(tmp_path, capsys):
    import json

    one = """[sweep]
scenario = "torque"
[[sweep.axis]]
path = "input.torques[0]"
values = {values}
"""
    spec = tmp_path / "s.toml"
    spec.write_text(one.format(values="[0.2, 0.4]"))
    out = tmp_path / "o"
    args = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--dt", "0.05",
            "--keep-trajectories"]
    assert main(args) == 0
    before = {r["input.torques[0]"]: r for r in _rows(out / "runs.csv")}
    spec.write_text(one.format(values="[0.4, 0.2, 0.1, 0.3]"))  # 0.2 and 0.4 swap
    assert main(args) == 0
    assert "4 of 4 runs ok (2 from an earlier sweep)" in capsys.readouterr().out
    rows = _rows(out / "runs.csv")
    assert [r["input.torques[0]"] for r in rows] == ["0.4", "0.2", "0.1", "0.3"]
    for r in rows:
        folder = out / "runs" / r["run"]
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["scenario"]["torques"][0] == float(r["input.torques[0]"])
        kept = np.genfromtxt(folder / "trajectory.csv", delimiter=",", names=True)
        assert np.all(kept["tau1"] == float(r["input.torques[0]"]))  # the run's own input
        if r["input.torques[0]"] in before:  # reused as it was
            assert r["max_abs_F"] == before[r["input.torques[0]"]]["max_abs_F"]
    assert not list((out / "runs").glob(".renumber-*"))
    # trajectories in another format: no row has one, every run is made again
    assert main([*args, "--format", "npz"]) == 0
    assert "4 of 4 runs ok; wrote" in capsys.readouterr().out
    assert all((out / "runs" / str(i) / "trajectory.npz").exists() for i in range(4))
    assert not list((out / "runs").glob("*/trajectory.csv"))


def test_params_on_the_command_line_are_the_base_robot(tmp_path, capsys):
    """``--params`` gives the base parameter file (the sweep file naming one too is one
    clear error); the swept key still overrides it."""
    params = cc.default_parameters().with_changes(tcp_mass=0.65)
    robot = tmp_path / "robot.toml"
    cc.save_parameters(params, robot)
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nscenario = "torque"\n[[sweep.axis]]\n'
                    'path = "input.torques[0]"\nvalues = [0.3]\n')
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--params", str(robot), "--out", str(out),
                 "--workers", "1", "--dt", "0.01"]) == 0
    (row,) = _rows(out / "runs.csv")
    import dataclasses

    from closedchain.simulation.scenario import S2

    single = cc.simulate(dataclasses.replace(S2, torques=(0.3, *S2.torques[1:])), params,
                         dt=0.01)
    assert float(row["max_abs_F"]) == pytest.approx(float(np.max(np.abs(single.F))),
                                                    rel=1e-9)
    spec.write_text(spec.read_text().replace('scenario = "torque"',
                                             'scenario = "torque"\nparams = "robot.toml"'))
    capsys.readouterr()
    assert main(["sweep", str(spec), "--params", str(robot), "--out", str(out)]) == 2
    assert "give one of the two" in capsys.readouterr().err


def test_a_cluster_whose_workers_lack_closedchain_is_one_clear_error(tmp_path):
    """A worker that cannot import closedchain (here a module of that name that fails)
    is found before any run; scheduler and worker on 127.0.0.1, stopped here."""
    from closedchain.study.cluster import loopback_cluster

    blocker = tmp_path / "block"
    blocker.mkdir()
    (blocker / "closedchain.py").write_text("raise ImportError('no closedchain here')\n")
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(t2=0.4))
    with loopback_cluster(1, timeout=60, worker_path=[str(blocker)]) as address:
        with pytest.raises(ScenarioError, match="a worker cannot run closedchain.*install"):
            run_sweep(load_sweep(spec), tmp_path / "o", scheduler=address, dt=0.05)
    assert not (tmp_path / "o" / "runs.csv").exists()  # refused before anything

def test_poles_are_swept_in_the_scenario_and_in_the_parameter_file(tmp_path):
    """``controller.tracking_poles[*]`` of S3 (the scenario names none: the parameter
    file's are put there) and ``params.controller.coupling_poles[*]`` of S2, each row
    equal to the single run with those poles."""
    import dataclasses

    from closedchain.params import ControllerParameters
    from closedchain.simulation.scenario import S3

    s3 = dataclasses.replace(S3, duration=1.0)
    res = cc.sweep({"scenario": s3, "axis": [{"path": "controller.tracking_poles[*]",
                                               "values": [-4.0, -7.0]}]},
                   tmp_path / "a", workers=1, dt=0.05)
    for row in res.rows:
        pole = row["controller.tracking_poles[*]"]
        single = cc.simulate(dataclasses.replace(s3, controller=dataclasses.replace(
            s3.controller, tracking_poles=(pole, pole))), dt=0.05)
        assert row["max_abs_tau"] == pytest.approx(float(np.max(np.abs(single.tau))),
                                                   rel=1e-9)
    assert res.rows[0]["max_abs_tau"] != pytest.approx(res.rows[1]["max_abs_tau"], rel=1e-3)
    # S3 starts off N: the coupling poles shape the constraint forces that pull it back
    res = cc.sweep({"scenario": s3, "axis": [
        {"path": "params.controller.coupling_poles[*]", "values": [-15.0, -40.0]}]},
        tmp_path / "b", workers=1, dt=0.01)
    base = cc.default_parameters()
    for row in res.rows:
        pole = row["params.controller.coupling_poles[*]"]
        params = base.with_changes(controller=ControllerParameters(
            coupling_poles=(pole, pole), tracking_poles=base.controller.tracking_poles))
        single = cc.simulate(s3, params, dt=0.01)
        assert row["max_abs_F"] == pytest.approx(float(np.max(np.abs(single.F))), rel=1e-9)
    assert res.rows[0]["max_abs_F"] != pytest.approx(res.rows[1]["max_abs_F"], rel=1e-3)


def test_a_built_in_scenario_keeps_its_rules_on_another_robot(tmp_path):
    """The torque scenario on a 2-arm robot: its torques are cycled to two arms, as in
    ``closedchain simulate torque --params two-arms.toml`` (a scenario file would be
    refused); each row equals that single run."""
    import dataclasses

    from closedchain.simulation.scenario import S2

    two = cc.default_parameters(2)
    res = cc.sweep({"scenario": "torque", "params": two,
                    "axis": [{"path": "input.torques[1]", "values": [0.05, -0.2]}]},
                   tmp_path / "o", workers=1, dt=0.01)
    assert res.ok == 2, [r["message"] for r in res.rows]
    for row in res.rows:
        sc = dataclasses.replace(S2, torques=(S2.torques[0], row["input.torques[1]"],
                                              *S2.torques[2:]))
        single = cc.simulate(sc, two, dt=0.01)
        assert row["max_abs_F"] == pytest.approx(float(np.max(np.abs(single.F))), rel=1e-9)


def test_a_message_of_several_lines_is_one_row_cell(tmp_path):
    """A parameter problem's report (a head line and its list) becomes one line of the
    row, the key that is wrong included; the good value's run is unaffected."""
    res = cc.sweep({"scenario": "torque",
                    "axis": [{"path": "robot.tcp_mass", "values": [0.5, -1.0]}]},
                   tmp_path / "o", workers=1, dt=0.05)
    good, bad = res.rows
    assert good["status"] == "ok" and bad["status"] == "error"
    assert "\n" not in bad["message"]
    assert "robot.tcp_mass: must be a non-negative number" in bad["message"]
    assert _rows(tmp_path / "o" / "runs.csv")[1]["message"] == bad["message"]


def test_default_inertias_follow_swept_masses(tmp_path):
    """A sweep of the outer links' masses on the default robot (inertias m l^2 / 12, not
    given): each row equals the robot built with those masses and default inertias."""
    import dataclasses

    from closedchain.params import ArmParameters

    res = cc.sweep({"scenario": "torque",
                    "axis": [{"path": "robot.arms[*].masses[1]", "values": [0.9]}]},
                   tmp_path / "o", workers=1, dt=0.01)
    base = cc.default_parameters()
    arms = tuple(ArmParameters(base=a.base, lengths=a.lengths, masses=(a.masses[0], 0.9),
                               elbow=a.elbow) for a in base.arms)
    params = dataclasses.replace(base, arms=arms)
    assert params.arms[0].inertias[1] == pytest.approx(0.9 * 0.35**2 / 12, rel=1e-15)
    single = cc.simulate("torque", params, dt=0.01)
    assert res.rows[0]["max_abs_F"] == pytest.approx(float(np.max(np.abs(single.F))),
                                                     rel=1e-9)
