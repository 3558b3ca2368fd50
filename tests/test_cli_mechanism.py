"""The command line for any mechanism: examples, simulate --example / --model, analyze.

The numbers are checked against independent values: the loop closure and the
pendulum's energy computed here in numpy from the written columns.
"""

from __future__ import annotations

import csv
import json
import textwrap

import numpy as np
import pytest

from closedchain.cli import main
from closedchain.examples import GALLERY, four_bar

PENDULUM = textwrap.dedent('''
    """A particle on a circle of radius 0.83 m under gravity, in Cartesian coordinates."""
    import sympy as sp
    from sympy.physics import mechanics as me
    import closedchain as cc

    def build():
        x, y, ux, uy = me.dynamicsymbols("x y u_x u_y")
        m, L, g = sp.symbols("m L g")
        N = me.ReferenceFrame("N")
        O = me.Point("O")
        O.set_vel(N, 0)
        P = O.locatenew("P", x * N.x + y * N.y)
        P.set_vel(N, ux * N.x + uy * N.y)
        s = me.System(N, O)
        s.add_coordinates(x, y)
        s.add_speeds(ux, uy)
        s.add_kdes(ux - x.diff(), uy - y.diff())
        s.add_bodies(me.Particle("p", P, m))
        s.add_holonomic_constraints(x**2 + y**2 - L**2)
        s.apply_uniform_gravity(-g * N.y)
        return cc.Mechanism.from_system(s, constants={m: 1.7, L: 0.83, g: 9.81})

    def with_start():
        mech = build()
        return {"mechanism": mech, "q": [0.83 * 0.6, -0.83 * 0.8], "u": [0.8, 0.6],
                "duration": 0.4}

    def broken():
        raise ValueError("no pendulum today")

    def not_a_mechanism():
        return 42
''')


def _read(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], float)


def test_examples_lists_the_gallery(capsys):
    assert main(["examples"]) == 0
    out = capsys.readouterr().out
    for name in GALLERY:
        assert name in out


def test_simulate_example_writes_contract_files(tmp_path, capsys):
    out = tmp_path / "fb"
    assert main(["simulate", "--example", "four_bar", "--out", str(out), "--dt", "0.01",
                 "--duration", "0.5", "--no-progress"]) == 0
    header, data = _read(out / "trajectory.csv")
    assert data.shape[0] == 51  # 0.5 s at 10 ms, both ends
    q = data[:, 1:4]
    d = four_bar.DEFAULTS
    th = np.cumsum(q, axis=1)
    x = d["l1"] + d["l2"] * np.cos(th[:, 0]) + d["l3"] * np.cos(th[:, 1]) + \
        d["l4"] * np.cos(th[:, 2])
    np.testing.assert_allclose(data[:, header.index("c_h1")], x, atol=1e-13)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mechanism"]["coordinates"] == ["q1", "q2", "q3"]
    assert summary["settings"]["dof"] == 1
    assert (out / "states.png").exists() and (out / "constraints.png").exists()
    assert "wrote" in capsys.readouterr().out


def test_simulate_model_file_conserves_the_pendulums_energy(tmp_path):
    model = tmp_path / "pendulum.py"
    model.write_text(PENDULUM)
    out = tmp_path / "p"
    assert main(["simulate", "--model", f"{model}:with_start", "--out", str(out),
                 "--rtol", "1e-11", "--atol", "1e-13", "--no-progress"]) == 0
    header, data = _read(out / "trajectory.csv")
    x, y, ux, uy = (data[:, header.index(k)] for k in ("x", "y", "u_x", "u_y"))
    energy = 1.7 * (ux**2 + uy**2) / 2 + 1.7 * 9.81 * y  # hand formula
    # a consistent start (on the circle, velocity tangent); rtol 1e-11 over 0.4 s
    assert (energy.max() - energy.min()) / np.max(1.7 * (ux**2 + uy**2) / 2) <= 1e-9
    np.testing.assert_allclose(x**2 + y**2, 0.83**2, atol=1e-10)
    assert data[-1, 0] == pytest.approx(0.4)


@pytest.mark.parametrize(("spec", "pattern"), [
    ("{model}:nothing", r"has no function 'nothing' \(functions there: broken, build"),
    ("{model}", r"write FILE.py:FUNCTION"),
    ("{model}:broken", r"broken\(\) raised ValueError: no pendulum today"),
    ("{model}:not_a_mechanism", r"returned int; it must return a closedchain.Mechanism"),
    ("{missing}:build", r"no such file"),
    ("{model}:build", r"no consistent state near the guess"),  # the origin: no start on N
])
def test_bad_models_are_one_line_errors(tmp_path, capsys, spec, pattern):
    model = tmp_path / "pendulum.py"
    model.write_text(PENDULUM)
    arg = spec.format(model=model, missing=tmp_path / "missing.py")
    code = main(["simulate", "--model", arg, "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    import re

    assert re.search(pattern, err), err


@pytest.mark.parametrize(("argv", "pattern"), [
    (["simulate", "paper", "--example", "four_bar"], r"give one of SCENARIO, --example"),
    (["simulate"], r"give one of SCENARIO"),
    (["simulate", "--example", "fourbar"], r"did you mean 'four_bar'"),
    (["simulate", "--example", "four_bar", "--params", "robot.toml"], r"--params is the robot"),
    (["simulate", "free", "--duration", "2"], r"--duration applies to --example"),
])
def test_bad_combinations_are_refused(argv, pattern, capsys, tmp_path):
    code = main([*argv, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    import re

    assert re.search(pattern, err), err


def test_analyze_example_json_has_the_redundancy_keys(capsys):
    assert main(["analyze", "--example", "four_bar", "--format", "json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert (rep["state_dim"], rep["manifold_dim"], rep["dof"]) == (6, 2, 1)
    assert rep["n_redundant_constraints"] == 0 and rep["regular"] is True
    assert rep["coordinates"] == ["q1", "q2", "q3"]


def test_robot_analyze_json_has_the_redundancy_keys(capsys):
    assert main(["analyze", "--format", "json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["n_redundant_constraints"] == 0
    assert rep["dof"] == 2 and rep["regular"] is True
