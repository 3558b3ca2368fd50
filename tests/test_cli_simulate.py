"""The simulate/reproduce CLI against robot.md's output contract.

Numbers are checked against analytic values (the constraint residual of a
consistent start, the commanded prestress), not against stored output.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from closedchain.cli import main
from closedchain.params import default_parameters, save_parameters
from closedchain.simulation import core

CONTRACT_COLUMNS = (
    "t, q11, q12, q21, q22, q31, q32, dq11, dq12, dq21, dq22, dq31, dq32, "
    "tau1, tau2, tau3, F1x, F1y, F2x, F2y, x_tcp, y_tcp, c1, c2, c3, c4"
).split(", ")
SUMMARY_KEYS = {"wall_time_s", "build_time_s", "n_rhs_evaluations",
                "max_constraint_residual", "energy_drift_rel"}


def _read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], float)


def test_simulate_torque_writes_contract(tmp_path, capsys):
    out = tmp_path / "s2"
    assert main(["simulate", "torque", "--out", str(out), "--dt", "0.01"]) == 0
    header, data = _read_csv(out / "trajectory.csv")
    assert header[: len(CONTRACT_COLUMNS)] == CONTRACT_COLUMNS
    # 0.6 s at 10 ms: 61 samples including both ends
    assert data.shape[0] == 61
    np.testing.assert_allclose(data[:, 0], np.arange(61) * 0.01, atol=1e-12)
    # the constant torques of S2 appear exactly in the tau columns
    i = header.index("tau1")
    np.testing.assert_array_equal(data[:, i : i + 3], np.tile([0.2, -0.1, 0.05], (61, 1)))
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["energy_drift_rel"] is None  # torques act
    # consistent start: residual at round-off over the whole run (1e-10 m, robot.md S1)
    assert summary["max_constraint_residual"] < 1e-10
    assert summary["solver"]["method"] == "CVODES"
    assert summary["solver"]["rtol"] == core.COMPILED_RTOL  # CVODES' default tolerances


def test_simulate_free_energy(tmp_path):
    out = tmp_path / "s1"
    assert main(["simulate", "free", "--out", str(out), "--rtol", "1e-11",
                 "--atol", "1e-13"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["energy_drift_rel"] is not None
    assert summary["energy_drift_rel"] <= 1e-9


def test_simulate_with_param_file_two_arms(tmp_path):
    pfile = tmp_path / "five_bar.toml"
    save_parameters(default_parameters(2), pfile)
    out = tmp_path / "s1_2"
    assert main(["simulate", "free", "--params", str(pfile), "--out", str(out),
                 "--dt", "0.01"]) == 0
    header, _ = _read_csv(out / "trajectory.csv")
    assert "q22" in header and "q31" not in header and "tau2" in header
    assert "F1x" in header and "F2x" not in header and "c2" in header and "c3" not in header


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "nosuch"], "unknown scenario 'nosuch'"),
        (["simulate", "papr"], "did you mean 'paper'"),
        (["simulate", "paper", "--method", "Euler"], "invalid choice"),
        (["simulate", "paper", "--rtol", "-1"], "positive"),
        (["simulate", "paper", "--rtol", "-1e-9"], "'-1e-9' must be a positive"),
        (["simulate", "free", "--dt", "2"], "--dt 2"),
        (["simulate", "paper", "--out", ""], "--out '': give the name of a folder"),
        (["simulate", "paper", "--dt", "abc"], "not a number"),
        (["simulate", "missing.toml"], "scenario file not found"),
    ],
)
def test_bad_cli_input(argv, needle, capsys, tmp_path):
    code = main(argv if "--out" in argv else [*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert "Traceback" not in err


def test_bad_scenario_file_names_key(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[scenario]\nduration = 1.0\n[input]\ntorqes = [0, 0, 0]\n')
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "input.torqes" in err and "did you mean 'torques'" in err and str(f) in err


def test_scenario_toml_syntax_error_has_line(tmp_path, capsys):
    f = tmp_path / "broken.toml"
    f.write_text('[scenario]\nduration = 1.0\n[start\n')
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "line 3" in capsys.readouterr().err


def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["simulate", "torque", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_path_leaving_workspace_refused(tmp_path, capsys):
    """A path that leaves the workspace is refused before the run, naming segment and arm."""
    f = tmp_path / "stretch.toml"
    # the TCP is driven along +x far enough that arm 2 (base (0.6, 0)) folds or arm 1
    # stretches; the workspace check refuses a path that leaves the workspace, so this
    # must be refused before the run (KinematicsError, exit 2)
    f.write_text(
        "[scenario]\nduration = 2.0\n[controller]\n[[controller.path]]\nline = 0.5\n"
        "[controller.timing]\nstart = 0.1\nduration = 1.0\n"
    )
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "segment 1" in err and "arm" in err
    assert "Traceback" not in err


def test_help_has_examples():
    for cmd in ("model", "analyze", "simulate", "reproduce"):
        proc = subprocess.run([sys.executable, "-m", "closedchain.cli", cmd, "--help"],
                              capture_output=True, text=True)
        assert proc.returncode == 0
        assert "example" in proc.stdout


def test_reproduce_writes_figures(tmp_path):
    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out), "--no-animation", "--dt", "0.005"]) == 0
    for name in ("fig3_robot", "fig4_coupling_errors", "fig5_joint_forces", "torques",
                 "tracking_error"):
        data = (out / f"{name}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
    header, data = _read_csv(out / "trajectory.csv")
    i = header.index("tau1")
    t = data[:, 0]
    # Sigma tau equals the commanded prestress y3 (0 before 2 s, -10 N m from 2 s on)
    expected = np.where(t >= 2.0, -10.0, 0.0)
    np.testing.assert_allclose(data[:, i : i + 3].sum(axis=1), expected, atol=1e-9)
    assert "x_ref" in header and "y_ref" in header


def test_near_singular_stop_keeps_partial_results(tmp_path, capsys, monkeypatch):
    """The stop mechanism: when the health measure |det D| / prod ||D_i|| drops below
    the threshold, the run stops with the time and condition numbers, and the samples
    computed so far are written.  The threshold is raised to 0.22 here so that the
    ordinary S3 motion trips it (a real singularity cannot be reached by a path the
    workspace check lets through)."""
    import closedchain.simulation.integrate as integrate

    monkeypatch.setattr(integrate, "HEALTH_MIN", 0.22)  # S3 starts at 0.243, dips to 0.212
    out = tmp_path / "stop"
    code = main(["simulate", "paper", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 3  # a run that had to stop: not the user's input
    assert "near-singular configuration at t = " in err
    assert "condition number" in err and "partial results" in err
    assert "Traceback" not in err
    header, data = _read_csv(out / "trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"]
    # the samples end before the stop time named in the message
    t_stop = float(err.split("at t = ")[1].split(" s")[0])
    assert data.shape[0] >= 1 and data[-1, 0] <= t_stop + 1e-12


def test_analyze_json_reports_irregular(monkeypatch, capsys):
    """A failing rank assumption still yields the JSON report (regular false, where)."""
    import closedchain.analysis as analysis
    from closedchain.errors import RankConditionError

    def fail(params):
        raise RankConditionError("step 2: rank M_B^2 is not constant", step=2,
                                 what="rank M_B", rank=3, expected=4, point=np.zeros(12))

    monkeypatch.setattr(analysis, "analyze_robot", fail)
    assert main(["analyze", "--format", "json"]) == 2
    cap = capsys.readouterr()
    report = json.loads(cap.out)
    assert report["regular"] is False
    assert report["error"]["step"] == 2 and report["error"]["rank"] == 3
    assert "rank M_B^2" in cap.err and "Traceback" not in cap.err


def test_unusable_cache_folder_falls_back(tmp_path, monkeypatch, capsys):
    """A cache path that is a file (or a read-only home) disables the cache, no error."""
    import closedchain.cache as cache

    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    monkeypatch.setenv("CLOSEDCHAIN_CACHE", str(blocker))
    monkeypatch.setattr(cache, "_unusable", False)
    assert main(["analyze", "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["manifold_dim"] == 4
    monkeypatch.setattr(cache, "_unusable", False)


def test_too_many_samples_refused(tmp_path, capsys):
    assert main(["simulate", "free", "--dt", "1e-9", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--dt" in err and "samples" in err


def test_duplicate_prestress_time_refused(tmp_path, capsys):
    f = tmp_path / "dup.toml"
    f.write_text("[scenario]\nduration = 1.0\n[controller]\n[[controller.path]]\nline = 0.01\n"
                 "[[controller.prestress]]\nt = 0.5\nvalue = -10\n"
                 "[[controller.prestress]]\nt = 0.5\nvalue = 5\n")
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "controller.prestress[2].t" in capsys.readouterr().err


def test_rhs_evaluation_cap_stops_with_partial_result():
    from closedchain.errors import SimulationError
    from closedchain.simulation.simulate import simulate

    # S3 needs 4422 evaluations; the first segment (0 - 0.5 s) alone needs more than 200
    with pytest.raises(SimulationError, match="after 200 right-hand-side evaluations") as exc:
        simulate("paper", max_rhs_evaluations=200)
    part = exc.value.partial
    assert part is not None and 0 < part.t.size and part.t[-1] < 0.5
    assert part.t[-1] <= exc.value.t + 1e-12
    # the samples kept are the true ones: consistent with a full run
    full = simulate("paper")
    np.testing.assert_allclose(part.q, full.q[: part.t.size], atol=1e-8)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [(lambda d: d["robot"]["arms"][1].update(base=[0.0, 0.0], ), "identical"),
     (lambda d: d["robot"].update(tcp_mass=1e308), "robot.tcp_mass: must not exceed")],
)
def test_degenerate_robots_refused(tmp_path, capsys, edit, needle):
    import tomllib

    from closedchain.params import dumps_parameters

    data = tomllib.loads(dumps_parameters(default_parameters()))
    edit(data)
    import tomli_w

    f = tmp_path / "robot.toml"
    f.write_text(tomli_w.dumps(data))
    assert main(["analyze", "--params", str(f)]) == 2
    err = capsys.readouterr().err
    assert needle in err and str(f) in err and "Traceback" not in err
