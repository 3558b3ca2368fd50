"""The README's file examples are valid: they load, and mean what the README says."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from closedchain.params import default_parameters, load_parameters
from closedchain.simulation.scenario import S3, load_scenario

README = Path(__file__).resolve().parents[1] / "README.md"


def _toml_blocks() -> list[str]:
    return re.findall(r"```toml\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_parameter_example_is_the_default_robot(tmp_path):
    block = next(b for b in _toml_blocks() if "[[robot.arms]]" in b)
    f = tmp_path / "robot.toml"
    f.write_text(block)
    p = load_parameters(f)
    # the README prints A3's y to 16 digits (0.5196152422706632, robot.md's value);
    # 0.3*sqrt(3) rounds to ...631: equal to one ulp
    np.testing.assert_allclose(p.vector(), default_parameters().vector(), rtol=0,
                               atol=2 * math.ulp(0.52))


def test_readme_scenario_example_is_s3(tmp_path):
    block = next(b for b in _toml_blocks() if "[scenario]" in b)
    f = tmp_path / "s.toml"
    f.write_text(block)
    sc = load_scenario(f)
    assert sc.duration == S3.duration
    assert sc.start.tcp_offset == S3.start.tcp_offset
    assert sc.start.angle_offsets_deg == S3.start.angle_offsets_deg
    assert sc.torques is None
    assert sc.controller.timing == S3.controller.timing
    assert sc.controller.prestress == S3.controller.prestress
    assert [dict(s) for s in sc.controller.path] == [dict(s) for s in S3.controller.path]


def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's Python example, run as written (in a temporary folder)."""
    block = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)[0]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own docs
    result = namespace["result"]
    assert (tmp_path / "out/s3/trajectory.csv").exists()
    assert (tmp_path / "out/s3/fig4_coupling_errors.png").exists()
    assert namespace["cda"].manifold_dim == 4
    np.testing.assert_allclose(result.tau.sum(axis=1), np.where(result.t >= 2.0, -10.0, 0.0),
                               atol=1e-9)


def test_readme_own_mechanism_example_runs_and_closes_the_loop(tmp_path, monkeypatch):
    """The README's four-bar, run as written: at most 30 lines, and its residual columns
    are the loop closure computed here in numpy from the q columns."""
    block = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)[1]
    assert len(block.strip().splitlines()) <= 30
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own docs
    run = namespace["run"]
    assert run.summary()["energy_drift_rel"] is None  # a torque acts
    q = run.q
    th = np.cumsum(q, axis=1)  # relative angles -> absolute angles of links 2..4
    lengths = (0.3, 0.7, 0.6)
    x = 0.8 + sum(ln * np.cos(th[:, k]) for k, ln in enumerate(lengths))
    y = sum(ln * np.sin(th[:, k]) for k, ln in enumerate(lengths))
    np.testing.assert_allclose(run.residuals, np.c_[x, y], atol=1e-13)
    assert np.max(np.abs(run.residuals)) < 1e-7  # consistent start, attractive N
    header = (tmp_path / "out/four_bar/trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:8] == ["t", "q1", "q2", "q3", "u1", "u2", "u3", "T"]
    assert {"lambda_h1", "lambda_h2", "c_h1", "c_h2", "energy"} <= set(header)


def test_readme_sweep_example_runs_and_its_rows_are_the_single_runs(tmp_path, monkeypatch):
    """The README's Python sweep, run as written: each row's peak force is that of the
    single simulate of S2 with that TCP mass."""
    import closedchain as cc

    block = next(b for b in re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
                 if "cc.sweep(" in b)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own docs
    result = namespace["result"]
    assert (tmp_path / "out/study/runs.csv").exists() and result.failed == 0
    for row in result.rows:
        single = cc.simulate("torque", default_parameters().with_changes(
            tcp_mass=row["robot.tcp_mass"]))
        assert math.isclose(row["max_abs_F"], float(np.max(np.abs(single.F))), rel_tol=1e-9)


def test_readme_sweep_file_example_loads_as_described(tmp_path):
    """The README's sweep file: two axes, the second a range of four TCP masses."""
    from closedchain.study import load_sweep

    block = next(b for b in _toml_blocks() if "[sweep]" in b)
    f = tmp_path / "study.toml"
    f.write_text(block)
    sweep = load_sweep(f)
    assert [a.path for a in sweep.axes] == ["input.torques[0]", "robot.tcp_mass"]
    np.testing.assert_allclose(sweep.axes[1].values, (0.5, 0.6, 0.7, 0.8), rtol=0,
                               atol=1e-15)  # linspace's ends exact, the middle to an ulp
    assert len(sweep.runs()) == 8
