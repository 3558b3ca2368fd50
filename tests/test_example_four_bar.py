"""The four-bar of sympy's documentation against sympy's own reduced equations.

Independent references (tests/conftest.py): sympy's reduced Kane equations
(``q1`` independent, ``q2, q3`` dependent, as sympy's documentation sets it
up), the KKT saddle-point solve of the cut-open tree, the closed-form residual
law and the energy from the hand formula below.  The parameters are not the
example's defaults (ground 0.83 m, crank 0.31 m, coupler 0.74 m, rocker
0.57 m, rho 2.3 kg/m, g 9.79 m/s^2: again a Grashof crank-rocker).

Hand formula of the energy: link k (length l_k, mass rho l_k, centroidal
inertia rho l_k^3 / 12) has absolute angle theta_k (theta_2 = q1, theta_3 =
q1 + q2, theta_4 = q1 + q2 + q3); its centre is at
``sum_{j<k} l_j e(theta_j) + l_k/2 e(theta_k)`` from the ground link's end
(``e(a) = (cos a, sin a)``), so ``V = sum rho l_k g y_k`` and ``T = sum (m v^2
+ I w^2) / 2``.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import double_pole_law, sympy_reduced_ode, sympy_saddle_point
from scipy.integrate import solve_ivp

import closedchain as cc
from closedchain.examples import four_bar

VALUES = {"l1": 0.83, "l2": 0.31, "l3": 0.74, "l4": 0.57, "rho": 2.3, "g": 9.79}


def torque(t: float) -> float:
    return 0.17 * math.sin(2.3 * t) + 0.05


@pytest.fixture(scope="module")
def built():
    system, inputs, constants = four_bar.system(**VALUES)
    mech = cc.Mechanism.from_system(system, inputs, constants)
    return system, inputs, constants, mech


@pytest.fixture(scope="module")
def start(built):
    mech = built[3]
    return cc.consistent_state(mech, q=[0.9, 1.6, 1.4], u=[1.3, 0.0, 0.0], keep=["q1", "u1"])


def closures(q: np.ndarray) -> np.ndarray:
    """The loop closure in numpy (link 1 is the ground from (-l1/2, 0) to (l1/2, 0))."""
    l1, l2, l3, l4 = (VALUES[k] for k in ("l1", "l2", "l3", "l4"))
    th2, th3, th4 = q[..., 0], q[..., 0] + q[..., 1], q[..., 0] + q[..., 1] + q[..., 2]
    x = l1 / 2 + l2 * np.cos(th2) + l3 * np.cos(th3) + l4 * np.cos(th4) + l1 / 2
    y = l2 * np.sin(th2) + l3 * np.sin(th3) + l4 * np.sin(th4)
    return np.stack([x, y], axis=-1)  # the end of link 4 minus the start of link 1


def energy(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """T + V of the three moving links by the hand formula of the module docstring."""
    lengths = [VALUES[k] for k in ("l2", "l3", "l4")]
    rho, g = VALUES["rho"], VALUES["g"]
    th = np.cumsum(q, axis=-1)
    w = np.cumsum(u, axis=-1)
    px, py = np.full(q.shape[0], VALUES["l1"] / 2), np.zeros(q.shape[0])
    vx, vy = np.zeros(q.shape[0]), np.zeros(q.shape[0])
    total = np.zeros(q.shape[0])
    for k, length in enumerate(lengths):
        c, s = np.cos(th[:, k]), np.sin(th[:, k])
        cy = py + length / 2 * s
        cvx, cvy = vx - length / 2 * s * w[:, k], vy + length / 2 * c * w[:, k]
        m = rho * length
        total += m * (cvx**2 + cvy**2) / 2 + m * length**2 / 12 * w[:, k] ** 2 / 2 + m * g * cy
        px, py = px + length * c, py + length * s
        vx, vy = vx - length * s * w[:, k], vy + length * c * w[:, k]
    return total


def test_analysis_of_the_cut_open_four_bar(built, start):
    """3 coordinates, 2 closures: restrictions c, c' -> dim N = 6 - 4 = 2, one dof."""
    rep = cc.analyze(built[3], *start)
    d = rep.to_dict()
    assert rep.regular
    assert (d["state_dim"], d["k_star"], d["manifold_dim"], d["dof"]) == (6, 2, 2, 1)
    assert d["n_redundant_constraints"] == 0 and d["constraint_forces_unique"]
    assert [s["rank_MB"] for s in d["steps"]] == [None, 0, 2]


def test_consistent_start_closes_the_loop(start):
    q0, u0 = start
    assert q0[0] == 0.9 and u0[0] == 1.3  # held
    np.testing.assert_allclose(closures(q0), 0.0, atol=1e-12)
    # c' = d/dt closures = 0: finite differences along u0 (h = 1e-6: error ~h^2 = 1e-12)
    h = 1e-6
    rate = (closures(q0 + h * u0) - closures(q0 - h * u0)) / (2 * h)
    np.testing.assert_allclose(rate, 0.0, atol=1e-9)


def test_motion_agrees_with_sympys_reduced_equations(built, start):
    system, inputs, constants, mech = built
    q0, u0 = start
    run = cc.simulate(mech, duration=2.0, q=q0, u=u0, inputs={"T": torque},
                      rtol=1e-10, atol=1e-12, dt=0.01)
    q1, q2, q3 = system.q
    u1, u2, u3 = system.u
    rhs, _ = sympy_reduced_ode(system, [q1], [q2, q3], [u1], [u2, u3], constants, inputs)
    ref = solve_ivp(lambda t, x: rhs(t, x, [torque(t)]), (0.0, 2.0), np.r_[q0, u0],
                    method="DOP853", rtol=1e-12, atol=1e-14, t_eval=run.t)
    # closedchain at rtol 1e-10 on angles ~2 rad, the reference at 1e-12: both far below
    # the 1e-7 rad of the issue (observed ~1e-9)
    assert np.max(np.abs(run.q - ref.y[:3].T)) <= 1e-7
    assert np.max(np.abs(run.u - ref.y[3:].T)) <= 1e-6  # rates up to ~10 rad/s
    # and the constraint residual columns are the numpy closure (round-off)
    np.testing.assert_allclose(run.residuals, closures(run.q), atol=1e-13)


def test_energy_is_conserved_without_torque(built, start):
    mech = built[3]
    run = cc.simulate(mech, duration=1.5, q=start[0], u=start[1], rtol=1e-11, atol=1e-13,
                      dt=0.005)
    e = energy(run.q, run.u)
    # the declared energy is the same quantity (round-off) ...
    np.testing.assert_allclose(run.declared["energy"][:, 0], e, rtol=0, atol=1e-11)
    # ... and it is conserved to the integration accuracy (rtol 1e-11 over ~500 steps)
    scale = np.max(np.abs(e - e.min())) + np.max(run.declared["kinetic_energy"])
    assert (e.max() - e.min()) / scale <= 1e-8
    assert run.energy_drift_rel is not None and run.energy_drift_rel <= 1e-8


def test_residuals_follow_the_double_pole_law_from_an_inconsistent_start(built, start):
    mech = built[3]
    q0 = start[0] + np.array([0.0, 0.031, -0.047])  # the loop opened by some mm
    u0 = start[1] + np.array([0.0, 0.2, -0.1])
    run = cc.simulate(mech, duration=0.6, q=q0, u=u0, inputs={"T": torque},
                      rtol=1e-12, atol=1e-14)
    e0 = closures(q0)
    h = 1e-6  # central difference of the closure along u0: error ~1e-12
    de0 = (closures(q0 + h * u0) - closures(q0 - h * u0)) / (2 * h)
    law = double_pole_law(run.t, e0, de0, 25.0)
    assert np.min(np.abs(e0)) > 1e-3  # a real test of the attraction
    # the law is exact for the closed loop; the integration at rtol 1e-12 on angles up to
    # ~5 rad and links under 1 m adds ~5e-12 m (observed 3e-12)
    assert np.max(np.abs(closures(run.q) - law)) <= 2e-11


def test_constraint_forces_match_the_saddle_point_solve(built, start):
    system, inputs, constants, mech = built
    run = cc.simulate(mech, duration=1.0, q=start[0], u=start[1], inputs={"T": torque},
                      rtol=1e-10, atol=1e-12, dt=0.01)
    solve = sympy_saddle_point(system, constants, inputs)
    for k in (10, 45, 99):
        _, lam = solve(run.q[k], run.u[k], [torque(run.t[k])])
        # on N (|c| ~ 1e-10) the feedback's -50 c' - 625 c is ~1e-7 m/s^2 next to
        # accelerations ~10: the forces (~10 N) agree to 1e-6 N
        np.testing.assert_allclose(run.constraint_forces[k], lam, rtol=0, atol=1e-6)


def test_main_writes_the_files_and_its_residuals_are_the_closure(tmp_path, capsys):
    traj = four_bar.main(str(tmp_path))
    assert "four-bar linkage" in capsys.readouterr().out
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], float)
    assert header[:7] == ["t", "q1", "q2", "q3", "u1", "u2", "u3"]
    q = data[:, 1:4]
    defaults = four_bar.DEFAULTS
    l1, l2, l3, l4 = (defaults[k] for k in ("l1", "l2", "l3", "l4"))
    th = np.cumsum(q, axis=1)
    x = l1 + l2 * np.cos(th[:, 0]) + l3 * np.cos(th[:, 1]) + l4 * np.cos(th[:, 2])
    y = l2 * np.sin(th[:, 0]) + l3 * np.sin(th[:, 1]) + l4 * np.sin(th[:, 2])
    np.testing.assert_allclose(data[:, header.index("c_h1")], x, atol=1e-13)
    np.testing.assert_allclose(data[:, header.index("c_h2")], y, atol=1e-13)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["max_constraint_residual"] == pytest.approx(
        float(np.max(np.abs(np.c_[x, y]))), rel=1e-9)
    assert (tmp_path / "sketch.png").stat().st_size > 0
    assert traj.inputs[:, 0] == pytest.approx(
        [four_bar.crank_torque(t) for t in traj.t], abs=1e-15)
