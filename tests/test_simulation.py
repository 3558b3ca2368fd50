"""Tests of closedchain.simulation against analytic laws and independent numbers.

Every expected value comes from robot.md, a closed-form solution of the
designed error dynamics, or an independent numpy computation (kinematics in
:mod:`closedchain.model.kinematics`, the model's M, C, G_F, G_tau, a
saddle-point solve) -- never from a stored snapshot of our own output.

Error laws used (double real pole ``-a``, ``e(0) = e0``, ``e'(0) = de0``)::

    e(t) = (e0 + (de0 + a e0) t) exp(-a t)

and for distinct poles ``-a, -b`` with ``de0 = 0``::

    e(t) = e0 (b exp(-a t) - a exp(-b t)) / (b - a)
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import (
    constraint_jacobian,
    double_pole_law,
    residuals_from_q,
    velocity_product,
)
from scipy.integrate import cumulative_simpson

import closedchain as cc
from closedchain.errors import (
    ClosedChainError,
    KinematicsError,
    ScenarioError,
    SimulationError,
)
from closedchain.model import kinematics
from closedchain.model.robot import build_robot
from closedchain.params import default_parameters, parameters_to_dict
from closedchain.simulation import core
from closedchain.simulation.scenario import S1, S2, S3, scenario_from_dict
from closedchain.simulation.simulate import (
    METHODS,
    _prepare_run,
    build_closed_loop,
    robot_outputs,
    simulate,
)

SQRT3 = math.sqrt(3.0)
HOME = np.array([0.3, 0.1 * SQRT3])  # robot.md: centroid of the three drives
P_S = HOME + np.array([-0.06, -0.05])  # robot.md S3 start TCP target
S3_OFFSETS_DEG = np.array([5.0, -4.0, -3.0, 2.0, 4.0, -3.0])
S3_END = P_S + np.array([0.06 + 0.04, 0.04 + 0.06])  # line +x, left arc r = 0.04, line +y
S3_LENGTH = 0.12 + 0.04 * math.pi / 2.0


# --------------------------------------------------------------------------- helpers
def index_at(t: np.ndarray, value: float) -> int:
    k = int(np.argmin(np.abs(t - value)))
    assert abs(t[k] - value) < 1e-12
    return k


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def params3():
    return default_parameters()


@pytest.fixture(scope="module")
def cl_s3(params3):
    """The compiled closed loop of the 3-arm TCP controller (shared by the S3 runs)."""
    return build_closed_loop(params3, controller_outputs=robot_outputs(params3))


@pytest.fixture(scope="module")
def s3(cl_s3):
    return simulate("paper", closed_loop=cl_s3)


@pytest.fixture(scope="module")
def s3_no_prestress(cl_s3):
    return simulate("paper", closed_loop=cl_s3, prestress=False)


# --------------------------------------------------------------------------- S3
def test_s3_start_is_the_inconsistent_start_of_robot_md(s3, params3):
    q0 = kinematics.inverse_kinematics(params3.arms, P_S) + np.deg2rad(S3_OFFSETS_DEG)
    # the start state is set, not integrated: exact up to the degree conversion
    np.testing.assert_allclose(s3.q[0], q0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s3.dq[0], 0.0)
    c0 = residuals_from_q(params3, q0)[0]
    assert np.min(np.abs(c0)) > 1e-3  # the tips do not meet: a real test of attraction
    assert not s3.consistent_start


def test_s3_every_coupling_error_follows_the_double_pole_law(s3, params3):
    # e0 = c(0) from the numpy kinematics; de0 = J(q0) dq0 = 0 since dq0 = 0 in S3
    c0 = residuals_from_q(params3, s3.q[0])[0]
    de0 = constraint_jacobian(params3, s3.q[0]) @ s3.dq[0]
    assert np.all(de0 == 0.0)
    expected = double_pole_law(s3.t, c0, de0, 25.0)  # poles -25, -25 (robot.md)
    from_q = residuals_from_q(params3, s3.q)
    # DOP853 at rtol 1e-9 / atol 1e-11 on angles ~1 rad and tips ~0.5 m gives
    # absolute residual errors of ~1e-10 m, below 1e-8 |e0| for |e0| >= 0.015 m
    for k in range(4):
        err = np.max(np.abs(from_q[:, k] - expected[:, k]))
        assert err <= 1e-8 * abs(c0[k]), (k, err, c0[k])
    # the reported residual columns are the same quantity (round-off only)
    np.testing.assert_allclose(s3.c, from_q, rtol=0, atol=1e-14)


def test_s3_figure4_quantities_follow_the_law(s3, params3):
    # figure 4: (r3e - r1e) . ex and . ey; both from the reported tips and from q
    d_tips = s3.tips[:, 2, :] - s3.tips[:, 0, :]
    tips_q = np.array([kinematics.tips(params3.arms, q) for q in s3.q])
    d_q = tips_q[:, 2, :] - tips_q[:, 0, :]
    np.testing.assert_allclose(d_tips, d_q, rtol=0, atol=1e-14)  # same formula, round-off
    e0 = d_q[0]
    expected = double_pole_law(s3.t, e0, np.zeros(2), 25.0)
    # same integration accuracy argument as for c (see above)
    for k in range(2):
        assert np.max(np.abs(d_q[:, k] - expected[:, k])) <= 1e-8 * abs(e0[k])


def test_s3_tracking_error_follows_the_s_plus_5_squared_law(s3, params3):
    # The I/O linearization acts on the whole closed loop (not only on N), so arm 1's
    # tip obeys e'' + 10 e' + 25 e = 0 even from the inconsistent start.
    q0 = s3.q[0]
    e0 = kinematics.tip_position(params3.arms[0], q0[0], q0[1]) - P_S
    de0 = kinematics.arm_jacobian(params3.arms[0], q0[0], q0[1]) @ s3.dq[0, :2]
    expected = double_pole_law(s3.t, e0, de0, 5.0)
    tcp = np.array([kinematics.tip_position(params3.arms[0], q[0], q[1]) for q in s3.q])
    np.testing.assert_allclose(s3.tcp, tcp, rtol=0, atol=1e-14)
    # integration error of the tip (~1e-10 m) against |e0| ~ 0.05 m
    assert np.max(np.abs(s3.tracking_error - expected)) <= 1e-8


def test_s3_reference_is_the_path_of_robot_md(s3):
    t, ref = s3.t, s3.reference
    before = t < 0.5
    after = t >= 3.0
    np.testing.assert_allclose(ref[before], np.broadcast_to(P_S, ref[before].shape), atol=1e-15)
    np.testing.assert_allclose(ref[after], np.broadcast_to(S3_END, ref[after].shape), atol=1e-14)
    # t = 1.75 s is tau = 1/2: s = L/2 = 0.0914 m, on the arc (0.06 m .. 0.1228 m)
    k = index_at(t, 1.75)
    phi = (S3_LENGTH / 2 - 0.06) / 0.04
    centre = P_S + np.array([0.06, 0.04])
    expected = centre + 0.04 * np.array([math.sin(phi), -math.cos(phi)])
    np.testing.assert_allclose(ref[k], expected, rtol=0, atol=1e-14)


def test_s3_sum_of_torques_is_the_commanded_prestress(s3):
    # robot.md: y3 = 0 for t < 2 s, -10 N m from t = 2 s on (right-continuous step)
    y3 = np.where(s3.t >= 2.0, -10.0, 0.0)
    assert s3.t[0] == 0.0 and s3.t[-1] == 4.0 and np.any(s3.t == 2.0)
    # tau is the algebraic solution D u = v - b with the row [1 1 1]: round-off only
    np.testing.assert_allclose(s3.tau.sum(axis=1), y3, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(s3.y3, y3)


def test_s3_prestress_is_internal(s3, s3_no_prestress):
    a, b = s3, s3_no_prestress
    np.testing.assert_array_equal(a.t, b.t)
    # the TCP path does not depend on y3 (it is not observable in y1, y2); both runs
    # are integrated to ~1e-11 m, so they agree to 1e-9 m
    assert np.max(np.abs(a.tcp - b.tcp)) <= 1e-9
    assert np.max(np.abs(a.q - b.q)) <= 1e-8  # joint angles too (dim N = 4 = sum rho)
    np.testing.assert_allclose(b.tau.sum(axis=1), 0.0, atol=1e-9)
    after = a.t >= 2.0
    # ... while the torques do change: -10 N m more in their sum (not a vacuous test)
    assert np.max(np.abs(a.tau[after] - b.tau[after])) > 1.0


def test_s3_joint_force_on_arm1_jumps_at_the_prestress_step(s3, s3_no_prestress):
    k = index_at(s3.t, 2.0)
    jump = np.linalg.norm(s3.F[k, :2] - s3.F[k - 1, :2])  # F1x, F1y at 1.999 s and 2.000 s
    assert jump > 1.0
    # without prestress the force is continuous: over 1 ms it moves by far less than 1 N
    calm = np.linalg.norm(s3_no_prestress.F[k, :2] - s3_no_prestress.F[k - 1, :2])
    assert calm < 0.01


def test_s3_joint_forces_match_an_independent_saddle_point_solve(s3, params3):
    """[M -G_F; J 0] [q''; F] = [G_tau tau - C; -(dJ/dt) dq] at samples on N."""
    model = build_robot(params3)
    for t in (1.2, 1.7, 2.0, 2.5, 3.5):
        k = index_at(s3.t, t)
        q, dq, tau = s3.q[k], s3.dq[k], s3.tau[k]
        assert np.max(np.abs(s3.c[k])) < 1e-10  # on N: the start residual has decayed
        x = np.r_[q, dq]
        m, c = model.evaluate("M", x), model.evaluate("C", x)
        g_f, g_tau = model.evaluate("G_F", x), model.evaluate("G_tau", x)
        jac = constraint_jacobian(params3, q)
        nf = jac.shape[0]
        kkt = np.block([[m, -g_f], [jac, np.zeros((nf, nf))]])
        rhs = np.r_[g_tau @ tau - c, -velocity_product(params3, q, dq)]
        forces = np.linalg.solve(kkt, rhs)[m.shape[0]:]
        # the feedback adds -50 c' - 625 c ~ 1e-8 m/s^2 to c'' and the KKT matrix has
        # condition ~1e1: the forces (~16 N) agree to far better than 1e-6 N
        np.testing.assert_allclose(s3.F[k], forces, rtol=0, atol=1e-6)


def test_custom_poles_give_their_own_analytic_laws(params3):
    """Distinct poles: e = e0 (b e^{-a t} - a e^{-b t}) / (b - a) for de0 = 0."""
    ctrl = dataclasses.replace(S3.controller, tracking_poles=(-4.0, -6.0),
                               coupling_poles=(-20.0, -30.0))
    res = simulate(dataclasses.replace(S3, duration=1.0, controller=ctrl))
    t = res.t[:, None]
    c0 = residuals_from_q(params3, res.q[0])[0]
    law_c = c0[None, :] * (30.0 * np.exp(-20.0 * t) - 20.0 * np.exp(-30.0 * t)) / 10.0
    c = residuals_from_q(params3, res.q)
    for k in range(4):  # same integration accuracy as the default S3 test
        assert np.max(np.abs(c[:, k] - law_c[:, k])) <= 1e-8 * abs(c0[k])
    e0 = kinematics.tip_position(params3.arms[0], res.q[0, 0], res.q[0, 1]) - P_S
    law_e = e0[None, :] * (6.0 * np.exp(-4.0 * t) - 4.0 * np.exp(-6.0 * t)) / 2.0
    assert np.max(np.abs(res.tracking_error - law_e)) <= 1e-8


# --------------------------------------------------------------------------- tracking law
def _consistent_offset_scenario(params) -> tuple[dict, np.ndarray, np.ndarray]:
    """The robot starts consistently at home + d while the reference starts at home.

    The angle offsets are the difference of two inverse kinematics solutions, so all
    tips meet at home + d (a consistent start); the reference then moves along a line
    and an arc.  Expected: e0 = d, de0 = 0.
    """
    d = np.array([0.012, -0.009])
    home = np.array(params.home_position)
    dq_deg = np.rad2deg(kinematics.inverse_kinematics(params.arms, home + d)
                        - kinematics.inverse_kinematics(params.arms, home))
    spec = {
        "scenario": {"name": "offset", "duration": 1.5},
        "start": {"angle_offsets_deg": [float(v) for v in dq_deg]},
        "controller": {"path": [{"line": 0.03}, {"arc": 0.02, "angle_deg": 60.0}],
                       "timing": {"start": 0.3, "duration": 0.8}},
    }
    return spec, d, np.zeros(2)


def _consistent_velocity_scenario(params) -> tuple[dict, np.ndarray, np.ndarray]:
    """Consistent start at home with TCP velocity v0: e0 = 0, de0 = v0."""
    v0 = np.array([0.04, -0.03])
    spec = {
        "scenario": {"name": "velocity", "duration": 1.5},
        "start": {"tcp_velocity": [float(v) for v in v0]},
        "controller": {"path": [{"line": 0.03, "heading_deg": 30.0}],
                       "timing": {"start": 0.3, "duration": 0.8}},
    }
    return spec, np.zeros(2), v0


@pytest.mark.parametrize("make", [_consistent_offset_scenario, _consistent_velocity_scenario],
                         ids=["position-offset", "velocity-offset"])
def test_tracking_error_from_a_consistent_start_follows_the_law(make, params3, cl_s3):
    spec, e0, de0 = make(params3)
    res = simulate(scenario_from_dict(spec), closed_loop=cl_s3)
    assert res.consistent_start
    # consistent: the residual stays at integration accuracy from t = 0 on
    assert np.max(np.abs(residuals_from_q(params3, res.q))) <= 1e-10
    np.testing.assert_allclose(res.reference[0], params3.home_position, atol=1e-15)
    expected = double_pole_law(res.t, e0, de0, 5.0)
    # |e| ~ 1e-2 m, integrated at rtol 1e-9: the tip is accurate to ~1e-10 m
    assert np.max(np.abs(res.tracking_error - expected)) <= 1e-7


# --------------------------------------------------------------------------- S1 / S2
def test_s1_energy_is_conserved_and_residual_stays_at_round_off(params3):
    res = simulate("free", rtol=1e-11, atol=1e-13)
    assert res.consistent_start and res.torque_free
    model = build_robot(params3)
    energy = np.array([0.5 * dq @ model.evaluate("M", np.r_[q, dq]) @ dq
                       for q, dq in zip(res.q, res.dq, strict=True)])
    np.testing.assert_allclose(res.energy, energy, rtol=1e-13)  # same T, round-off
    drift = (energy.max() - energy.min()) / energy[0]
    assert drift <= 1e-9  # robot.md S1 (observed ~1e-15)
    assert res.energy_drift_rel is not None and res.energy_drift_rel <= 1e-9
    c = residuals_from_q(params3, res.q)
    assert np.max(np.abs(c)) <= 1e-10
    assert res.max_constraint_residual <= 1e-10
    # the start of S1: TCP at home moving at (0.10, 0.05) m/s, all tips together
    tips0 = kinematics.tips(params3.arms, res.q[0])
    np.testing.assert_allclose(tips0, np.broadcast_to(HOME, (3, 2)), atol=1e-15)
    for i, arm in enumerate(params3.arms):
        rows = slice(2 * i, 2 * i + 2)
        v = kinematics.arm_jacobian(arm, *res.q[0, rows]) @ res.dq[0, rows]
        np.testing.assert_allclose(v, [0.10, 0.05], atol=1e-15)


def test_s2_work_of_the_torques_equals_the_change_of_kinetic_energy():
    # on N the joint forces do no work (F . c' = 0), so dT/dt = sum tau_i q_i1'
    res = simulate("torque")
    np.testing.assert_array_equal(res.tau, np.broadcast_to([0.2, -0.1, 0.05], res.tau.shape))
    power = np.sum(res.tau * res.dq[:, 0::2], axis=1)
    work = cumulative_simpson(power, x=res.t, initial=0.0)
    # Simpson at 1 ms on a smooth power ~1 W: quadrature error ~1e-13 J; T ~ 0.1 J
    np.testing.assert_allclose(res.energy - res.energy[0], work, rtol=0, atol=1e-10)
    assert res.energy_drift_rel is None  # torques act: no drift figure (robot.md)


# --------------------------------------------------------------------------- integrators
def test_offered_integrators_are_those_of_the_issue():
    assert set(METHODS) == {"CVODES", "CVODES-BDF", "RK45", "DOP853", "Radau", "BDF", "LSODA"}
    assert METHODS[0] == "CVODES"  # the default: SUNDIALS on the compiled closed loop


@pytest.fixture(scope="module")
def s3_short_reference(cl_s3):
    """S3 over 1 s (crossing the 0.5 s breakpoint) with DOP853 at rtol 1e-12."""
    return simulate(dataclasses.replace(S3, duration=1.0), closed_loop=cl_s3,
                    method="DOP853", rtol=1e-12, atol=1e-14)


@pytest.fixture(scope="module")
def cl_s3_jac(params3):
    return build_closed_loop(params3, controller_outputs=robot_outputs(params3), jacobian=True)


@pytest.mark.parametrize("method", ["CVODES", "CVODES-BDF", "RK45", "DOP853", "Radau", "BDF",
                                    "LSODA"])
def test_every_integrator_runs_s3_and_agrees_with_the_tight_reference(
    method, cl_s3, cl_s3_jac, s3_short_reference, params3
):
    rtol = 1e-7
    cl = cl_s3_jac if method in ("CVODES-BDF", "Radau", "BDF", "LSODA") else cl_s3
    res = simulate(dataclasses.replace(S3, duration=1.0), closed_loop=cl, method=method,
                   rtol=rtol, atol=1e-9)
    assert res.settings["method"] == method
    assert ("SUNDIALS" in res.settings["integrator"]) == method.startswith("CVODES")
    ref = s3_short_reference
    np.testing.assert_array_equal(res.t, ref.t)
    # the error dynamics are exponentially stable (poles -5, -25), so the global error
    # stays of the order of the local tolerance: bound 10 rtol on angles of ~2 rad
    assert np.max(np.abs(res.q - ref.q)) <= 10 * rtol
    assert np.max(np.abs(res.tcp - ref.tcp)) <= 10 * rtol
    # the reference itself obeys the analytic coupling law (anchors the comparison)
    c0 = residuals_from_q(params3, ref.q[0])[0]
    law = double_pole_law(ref.t, c0, np.zeros(4), 25.0)
    assert np.max(np.abs(residuals_from_q(params3, ref.q) - law)) <= 1e-10 * np.max(np.abs(c0))


# --------------------------------------------------------------------------- output contract
def contract_columns(n: int, reference: bool) -> list[str]:
    """robot.md's column list, grown for n arms."""
    q = [f"q{i}{j}" for i in range(1, n + 1) for j in (1, 2)]
    cols = ["t", *q, *("d" + s for s in q), *(f"tau{i}" for i in range(1, n + 1)),
            *(f"F{i}{a}" for i in range(1, n) for a in "xy"), "x_tcp", "y_tcp",
            *(f"c{k}" for k in range(1, 2 * (n - 1) + 1))]
    return cols + (["x_ref", "y_ref"] if reference else [])


SUMMARY_KEYS = {"wall_time_s", "build_time_s", "n_rhs_evaluations", "max_constraint_residual",
                "energy_drift_rel", "parameters", "scenario", "solver", "version"}


def read_outputs(result, directory):
    paths = result.save(directory)
    assert paths["trajectory"] == directory / "trajectory.csv"
    assert paths["summary"] == directory / "summary.json"
    with open(directory / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    summary = json.loads((directory / "summary.json").read_text())
    return header, data, summary


def check_contract(result, params, directory, *, reference: bool, torque_free: bool):
    n = params.n_arms
    header, data, summary = read_outputs(result, directory)
    expected = contract_columns(n, reference)
    # the contract's columns, in its order; more columns may follow
    assert header[: len(expected)] == expected
    assert len(set(header)) == len(header)
    col = {name: data[:, i] for i, name in enumerate(header)}
    assert data.shape[0] == result.t.size
    np.testing.assert_allclose(col["t"], np.arange(data.shape[0]) * 1e-3, atol=1e-12)
    # independent: arm 1's tip and the residuals from the q columns by numpy kinematics
    q = np.column_stack([col[f"q{i}{j}"] for i in range(1, n + 1) for j in (1, 2)])
    tip1 = np.array([kinematics.tip_position(params.arms[0], a, b) for a, b in q[:, :2]])
    np.testing.assert_allclose(np.column_stack([col["x_tcp"], col["y_tcp"]]), tip1, atol=1e-14)
    c = np.column_stack([col[f"c{k}"] for k in range(1, 2 * n - 1)])
    np.testing.assert_allclose(c, residuals_from_q(params, q), atol=1e-14)
    # summary.json
    assert SUMMARY_KEYS <= set(summary)
    assert summary["parameters"] == json.loads(json.dumps(parameters_to_dict(params)))
    assert summary["solver"]["method"] == "CVODES"
    assert "SUNDIALS" in summary["settings"]["integrator"]
    assert (summary["solver"]["rtol"], summary["solver"]["atol"]) == (
        core.COMPILED_RTOL, core.COMPILED_ATOL)  # CVODES' defaults
    assert summary["scenario"]["name"] == result.scenario.name
    assert isinstance(summary["version"], str) and summary["version"]
    assert isinstance(summary["n_rhs_evaluations"], int) and summary["n_rhs_evaluations"] > 0
    assert summary["wall_time_s"] > 0 and summary["build_time_s"] >= 0
    mask = np.ones(col["t"].size, bool) if result.consistent_start else col["t"] >= 0.5
    assert summary["max_constraint_residual"] == pytest.approx(np.max(np.abs(c[mask])),
                                                               rel=1e-12)
    if torque_free:
        model = build_robot(params)
        dq = np.column_stack([col["d" + f"q{i}{j}"] for i in range(1, n + 1) for j in (1, 2)])
        energy = np.array([0.5 * v @ model.evaluate("M", np.r_[a, v]) @ v
                           for a, v in zip(q, dq, strict=True)])
        expected_drift = (energy.max() - energy.min()) / energy[0]
        assert summary["energy_drift_rel"] == pytest.approx(expected_drift, rel=1e-3, abs=1e-13)
    else:
        assert summary["energy_drift_rel"] is None
    return header, col, summary


@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_contract_free_run(n_arms, tmp_path):
    params = default_parameters(n_arms)
    res = simulate(dataclasses.replace(S1, duration=0.05), params)
    header, _, _ = check_contract(res, params, tmp_path, reference=False, torque_free=True)
    assert "x_ref" not in header
    if n_arms == 4:
        assert {"q41", "q42", "dq42", "tau4", "F3x", "F3y", "c5", "c6"} <= set(header)
        assert "F4x" not in header and "c7" not in header


def test_contract_two_arm_paper_is_the_square_case(tmp_path):
    params = default_parameters(2)
    res = simulate(dataclasses.replace(S3, duration=0.6), params)
    assert res.y3 is None  # five-bar: no redundant drive, no y3
    assert res.tau.shape == (res.t.size, 2)
    header, _, _ = check_contract(res, params, tmp_path, reference=True, torque_free=False)
    assert "y3_ref" not in header
    # tracking law (s+5)^2 also holds for the five-bar from its inconsistent start
    q0 = res.q[0]
    p_s = np.array(params.home_position) + np.array([-0.06, -0.05])
    e0 = kinematics.tip_position(params.arms[0], q0[0], q0[1]) - p_s
    assert np.max(np.abs(res.tracking_error - double_pole_law(res.t, e0, np.zeros(2), 5.0))) \
        <= 1e-8


def test_four_arm_paper_needs_extra_outputs():
    params = default_parameters(4)
    with pytest.raises(ScenarioError, match="extra outputs") as err:
        simulate("paper", params)
    assert "controller.extra_outputs" in str(err.value) and "2 rows of 4" in str(err.value)


def test_four_arm_paper_with_extra_outputs(tmp_path):
    params = default_parameters(4)
    spec = {
        "scenario": {"name": "four", "duration": 0.6},
        "start": {"tcp_offset": [-0.06, -0.05]},
        "controller": {"path": [{"line": 0.03}], "timing": {"start": 0.1, "duration": 0.4},
                       "extra_outputs": [[1, 1, 1, 1], [1, -1, 1, -1]],
                       "prestress": [{"t": 0.3, "value": -10.0}]},
    }
    res = simulate(scenario_from_dict(spec), params)
    header, col, _ = check_contract(res, params, tmp_path, reference=True, torque_free=False)
    assert {"tau4", "F3x", "c5"} <= set(header)
    # y3 = sum tau follows its step, y4 = tau1 - tau2 + tau3 - tau4 is held at 0
    y3 = np.where(res.t >= 0.3, -10.0, 0.0)
    np.testing.assert_allclose(res.tau.sum(axis=1), y3, atol=1e-9)
    np.testing.assert_allclose(res.tau @ np.array([1.0, -1.0, 1.0, -1.0]), 0.0, atol=1e-9)
    np.testing.assert_allclose(res.tracking_error, 0.0, atol=1e-9)  # consistent, on path


# --------------------------------------------------------------------------- clean errors
def test_unreachable_path_names_the_segment_and_arm():
    # from home (0.3, 0.1732): 0.05 m along +x, then up along x = 0.35; arm 3 (base
    # (0.3, 0.5196)) gets closer than l2 - l1 = 0.1 m at y = 0.5196 - sqrt(0.1^2 - 0.05^2)
    spec = {"scenario": {"duration": 1.0},
            "controller": {"path": [{"line": 0.05}, {"line": 1.0, "heading_deg": 90.0}]}}
    with pytest.raises(KinematicsError) as err:
        simulate(scenario_from_dict(spec))
    y_exit = 0.3 * SQRT3 - math.sqrt(0.1**2 - 0.05**2)
    s_exit = 0.05 + (y_exit - 0.1 * SQRT3)
    e = err.value
    assert isinstance(e, ClosedChainError)
    assert e.arm == 3 and e.segment == 2
    assert abs(e.s - s_exit) <= 1.05 / 2000 + 1e-9  # within one workspace-check sample
    assert "segment 2" in str(e) and "arm 3" in str(e)


def test_unreachable_start_names_the_arm():
    spec = {"scenario": {"duration": 0.1}, "start": {"tcp_offset": [0.5, 0.5]}}
    with pytest.raises(KinematicsError, match=r"out of reach.*arm"):
        simulate(scenario_from_dict(spec))


def test_stretched_start_is_refused_as_singular(params3):
    # home + offset at distance l1 + l2 = 0.6 m from A1: arm 1 would be stretched
    direction = HOME / np.linalg.norm(HOME)
    offset = 0.6 * direction - HOME
    spec = {"scenario": {"duration": 0.1}, "start": {"tcp_offset": [float(v) for v in offset]}}
    with pytest.raises(KinematicsError, match=r"arm 1.*singular|singular.*arm 1|arm 1") as err:
        simulate(scenario_from_dict(spec))
    assert "singular" in str(err.value)


def test_near_singular_start_stops_the_run_with_time_and_condition(params3):
    """Arm 1 stretched to within 1e-7 rad: the decoupling matrix is near-singular."""
    ang = math.atan2(HOME[1], HOME[0])
    q1, q2 = ang - 0.5e-7, ang + 0.5e-7
    tip = kinematics.tip_position(params3.arms[0], q1, q2)
    q = np.r_[q1, q2, kinematics.inverse_kinematics(params3.arms[1:], tip)]
    spec = {"scenario": {"duration": 0.5},
            "start": {"q": [float(v) for v in q], "dq": [0.0] * 6},
            "controller": {"path": [{"line": 0.05, "heading_deg": math.degrees(ang) + 180.0}],
                           "timing": {"start": 0.0, "duration": 0.4}}}
    with pytest.raises(SimulationError, match=r"t = [0-9.e+-]+ s") as err:
        simulate(scenario_from_dict(spec))
    e = err.value
    assert isinstance(e, ClosedChainError)
    assert e.t is not None and 0.0 <= e.t < 0.01
    assert "condition number" in str(e)
    assert e.partial is not None and e.partial.error == str(e)


@pytest.mark.parametrize(
    ("n_arms", "rows"),
    [(4, [[1, 1, 1, 1], [2, 2, 2, 2]]),  # linearly dependent extra outputs
     (3, [[0, 0, 0]])],  # a zero prestress row
)
def test_singular_extra_outputs_are_refused_before_the_run(n_arms, rows):
    # D has dependent rows at every state: refused up front, naming the key
    spec = {"scenario": {"duration": 0.05},
            "controller": {"path": [{"line": 0.01}], "extra_outputs": rows}}
    with pytest.raises(ScenarioError, match=r"controller.extra_outputs.*dependent"):
        simulate(scenario_from_dict(spec, source="x.toml"), default_parameters(n_arms))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [({"method": "Euler"}, r"^method='Euler'.*RK45"),
     ({"rtol": 0.0}, r"^rtol=0"),
     ({"atol": -1.0}, r"^atol=-1"),
     ({"rtol": 1e-16}, r"machine epsilon"),
     ({"dt": 2.0}, r"^dt=2"),
     ({"coupling_poles": [1.0, -2.0]}, r"coupling_poles.*negative")],
)
def test_bad_solver_settings_are_refused_in_the_librarys_words(kwargs, pattern):
    """The library names its keywords (the CLI its flags: test_cli_simulate)."""
    from closedchain.errors import SettingsError

    mech = kwargs.pop("coupling_poles", None)
    with pytest.raises(SettingsError, match=pattern):
        if mech is None:
            simulate(dataclasses.replace(S1, duration=1.0), **kwargs)
        else:
            m = cc.robot_mechanism(default_parameters())
            q0, u0 = m.split(_prepare_run(default_parameters(), S1, 1e-3, True).x0)
            simulate(m, duration=0.1, q=q0, u=u0, coupling_poles=mech)


def test_torques_of_the_wrong_length_are_refused():
    sc = dataclasses.replace(S2, torques=(0.1, 0.2), source="my.toml")
    with pytest.raises(ScenarioError, match=r"my.toml: input.torques has 2 entries for a 3-arm"):
        simulate(sc)


def test_builtin_torques_are_cycled_to_the_arm_count():
    """S2's three torques on a 4-arm robot: (0.2, -0.1, 0.05, 0.2), said in the notes."""
    res = simulate(dataclasses.replace(S2, duration=0.01), default_parameters(4))
    np.testing.assert_array_equal(res.tau[0], [0.2, -0.1, 0.05, 0.2])
    assert any("cycled" in note for note in res.settings["notes"])


def test_error_classes_are_closedchain_errors():
    for cls in (ScenarioError, KinematicsError, SimulationError):
        assert issubclass(cls, ClosedChainError)


def test_vm_fallback_matches_compiled_code(monkeypatch):
    """Without a C compiler the same CasADi functions run in CasADi's VM: a second
    evaluation path of the same expressions.  S2 over 0.3 s must agree to integration
    round-off (1e-9 rad: the two paths differ only in floating-point evaluation order)."""
    from dataclasses import replace as dc_replace

    from closedchain.simulation.scenario import S2

    sc = dc_replace(S2, duration=0.3)
    native = simulate(sc)
    monkeypatch.setenv("CLOSEDCHAIN_NO_COMPILE", "1")
    vm = simulate(sc)
    assert vm.stats["n_rhs_evaluations"] > 0
    np.testing.assert_allclose(vm.q, native.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(vm.F, native.F, rtol=0, atol=1e-7)
