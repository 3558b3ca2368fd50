"""The workspace atlas (issue 10, part 2) against geometry and independent numpy.

* ``reachable`` against the annulus of every arm, computed here;
* ``cond_coupling`` against ``cond(J M^-1 J^T)`` from the mass matrix and the
  constraint Jacobian by hand (conftest), at the inverse kinematics computed by
  closedchain's scalar routine, for the default robot and an asymmetric one with an
  elbow -1;
* ``torque_per_force`` of a five-bar (square: the torques are unique) against the full
  static equilibrium solved for 720 force directions.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import constraint_jacobian, numpy_mass_matrix

import closedchain as cc
from closedchain.cli import main
from closedchain.model import kinematics
from closedchain.params import ArmParameters
from closedchain.workspace import workspace_atlas


def _asymmetric() -> cc.RobotParameters:
    base = cc.default_parameters()
    arms = list(base.arms)
    arms[1] = ArmParameters(base=(0.62, 0.03), lengths=(0.28, 0.33), masses=(1.0, 0.7),
                            inertias=(0.008, 0.005), elbow=-1)
    arms[2] = ArmParameters(base=(0.27, 0.55), lengths=(0.22, 0.38), masses=(1.4, 0.5),
                            inertias=(0.006, 0.007), elbow=1)
    return base.with_changes(arms=tuple(arms), home=(0.3, 0.2))


@pytest.fixture(scope="module", params=["default", "asymmetric"])
def atlas(request):
    params = cc.default_parameters() if request.param == "default" else _asymmetric()
    return workspace_atlas(params, resolution=30)


def test_reachable_is_the_intersection_of_the_annuli(atlas):
    inside = np.ones(atlas.x.size, bool)
    for arm in atlas.params.arms:
        l1, l2 = arm.lengths
        rho = np.hypot(atlas.x - arm.base[0], atlas.y - arm.base[1])
        inside &= (rho > abs(l1 - l2) + 1e-9) & (rho < l1 + l2 - 1e-9)
    np.testing.assert_array_equal(atlas.reachable, inside)
    assert 0.2 < inside.mean() < 0.9  # a real region, not an empty or a full grid
    assert np.all(np.isnan(atlas.cond_coupling[~inside]))


def test_cond_coupling_equals_an_independent_computation(atlas):
    params = atlas.params
    idx = np.flatnonzero(atlas.reachable)[:: max(1, atlas.reachable.sum() // 25)]
    for k in idx:
        q = kinematics.inverse_kinematics(params.arms, (atlas.x[k], atlas.y[k]))
        jc = constraint_jacobian(params, q)
        mb = jc @ np.linalg.solve(numpy_mass_matrix(params, q), jc.T)
        assert atlas.cond_coupling[k] == pytest.approx(np.linalg.cond(mb), rel=1e-6)


def test_torque_per_force_of_a_five_bar_is_the_static_equilibrium():
    base = cc.default_parameters()
    params = base.with_changes(arms=base.arms[:2], home=None)
    atlas = workspace_atlas(params, resolution=14)
    angles = np.linspace(0.0, np.pi, 720, endpoint=False)  # |tau| is odd in f
    idx = np.flatnonzero(atlas.reachable)
    assert idx.size > 20
    for k in idx[::5]:
        q = kinematics.inverse_kinematics(params.arms, (atlas.x[k], atlas.y[k]))
        jc = constraint_jacobian(params, q)
        b = np.zeros((4, 2))
        b[0, 0] = b[2, 1] = 1.0
        je = np.zeros((2, 4))
        je[:, :2] = kinematics.arm_jacobian(params.arms[0], q[0], q[1])
        system = np.hstack([b, jc.T])  # [B J_c^T] [tau; F] = -J_e^T f
        worst = 0.0
        for a in angles:
            f = np.array([np.cos(a), np.sin(a)])
            tau = np.linalg.solve(system, -je.T @ f)[:2]
            worst = max(worst, np.max(np.abs(tau)))
        assert atlas.torque_per_force[k] == pytest.approx(worst, rel=1e-5)


def test_the_cli_writes_the_atlas(tmp_path, capsys):
    assert main(["workspace", "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "workspace.csv").read_text().splitlines()
    assert lines[0] == "x,y,reachable,cond_coupling,cond_decoupling,torque_per_force"
    assert len(lines) - 1 >= 2000
    for name in ("cond_coupling", "cond_decoupling", "torque_per_force"):
        assert (tmp_path / f"workspace_{name}.png").stat().st_size > 1000
    assert main(["workspace", "--resolution", "1", "--out", str(tmp_path)]) == 2
    assert "--resolution 1" in capsys.readouterr().err


def test_simulate_warns_before_a_run_whose_path_passes_near_a_singular_region(monkeypatch):
    """The same measures as the atlas along the path: S3 stays far from any singular
    region (no note); with the threshold lowered below S3's own conditioning the note
    names the matrix, s and the segment, where the condition number is largest."""
    import closedchain.workspace as ws
    from closedchain.simulation import loop_cache

    loop_cache.clear()
    res = cc.simulate("paper", dt=0.01)
    assert not [n for n in res.settings["notes"] if "singular region" in n]
    monkeypatch.setattr(ws, "PATH_COND_WARN", 5.0)
    loop_cache.clear()
    from closedchain.simulation import simulate as sim

    sim._PREPARED.clear()
    res = cc.simulate("paper", dt=0.01)
    notes = [n for n in res.settings["notes"] if "singular region" in n]
    assert notes and "J M^-1 J^T" in notes[0] and "segment" in notes[0] and "s = " in notes[0]
    again = cc.simulate("paper", dt=0.02)  # another run on the reused loop: the note too
    assert again.settings["closed_loop"] == "reused"
    assert [n for n in again.settings["notes"] if "singular region" in n] == notes
    sim._PREPARED.clear()
