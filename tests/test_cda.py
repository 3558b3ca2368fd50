"""Tests of the constraint dynamics algorithm (paper §3.2) on systems with known answers.

Every expected number is derived by hand (in the docstrings) or computed by an
independent numpy path (kinematics, hand-formula mass matrix); none is a
snapshot of the algorithm's own output.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from closedchain.analysis import analyze_robot, nominal_state
from closedchain.cda.algorithm import constraint_dynamics
from closedchain.descriptor.system import InputAffineSystem
from closedchain.errors import RankConditionError
from closedchain.examples import linear_chain, pendulum
from closedchain.feedback.coupling import coupling_feedback
from closedchain.model import kinematics as kin
from closedchain.model.robot import build_robot
from closedchain.params import ArmParameters, RobotParameters, default_parameters


@pytest.fixture(scope="module")
def robot():
    """The default 3-arm robot: (model, cda, feedback)."""
    return analyze_robot(default_parameters(3))


def hand_mass_matrix(params: RobotParameters, q: np.ndarray) -> np.ndarray:
    """Block-diagonal M from the two-link formula (see tests/test_model.py)."""
    me = params.tcp_mass / params.n_arms
    n = 2 * params.n_arms
    M = np.zeros((n, n))
    for i, arm in enumerate(params.arms):
        (l1, l2), (m1, m2), (th1, th2) = arm.lengths, arm.masses, arm.inertias
        k = l1 * l2 * (m2 / 2 + me) * math.cos(q[2 * i] - q[2 * i + 1])
        M[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [
            [th1 + l1**2 * (m1 / 4 + m2 + me), k],
            [k, th2 + l2**2 * (m2 / 4 + me)],
        ]
    return M


def hand_constraint_jacobian(arms, q: np.ndarray) -> np.ndarray:
    """dc/dq of c = [r_1e - r_ne; ...] from the numpy arm Jacobians."""
    n_arms = len(arms)
    J = np.zeros((2 * (n_arms - 1), 2 * n_arms))
    jn = kin.arm_jacobian(arms[-1], q[-2], q[-1])
    for i in range(n_arms - 1):
        J[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = kin.arm_jacobian(arms[i], q[2 * i], q[2 * i + 1])
        J[2 * i : 2 * i + 2, -2:] = -jn
    return J


def states_on_N(params: RobotParameters, rng: np.random.Generator, k: int) -> list[np.ndarray]:
    """Consistent states: every tip at one TCP point, every tip with one TCP velocity."""
    home = np.array(params.home_position)
    out = []
    for _ in range(k):
        q = kin.inverse_kinematics(params.arms, home + rng.uniform(-0.04, 0.04, 2))
        dq = kin.consistent_velocities(params.arms, q, rng.uniform(-0.2, 0.2, 2))
        out.append(np.r_[q, dq])
    return out


def evaluate(cda, expr: ca.SX, x: np.ndarray) -> np.ndarray:
    s = cda.system
    return np.array(ca.Function("f", [s.x, s.p], [expr])(x, s.p_value))


# ----------------------------------------------------------------- the robot
def test_robot_steps_ranks_and_dimensions(robot):
    """Hand derivation (paper §3.5): c depends on q only, so L_B c = 0 (rank 0) and
    c' = J dq are 4 new restrictions; the forces reach c'' through J M^-1 J^T, which is
    regular (rank 4 = p_c), so k* = 2, 4 + 4 restrictions, dim N = 12 - 8 = 4, dof 2,
    and 7 - 4 = 3 free inputs (the torques)."""
    _, cda, _ = robot
    assert [st.rank_MB for st in cda.steps] == [None, 0, 4]
    assert [st.n_new_restrictions for st in cda.steps] == [4, 4, 0]
    assert cda.k_star == 2
    assert cda.n_restrictions == 8
    assert cda.system.state_dim == 12
    assert cda.manifold_dim == 4
    assert cda.dof == 2
    assert cda.free_inputs == 3
    assert [r.level for r in cda.restrictions] == [0] * 4 + [1] * 4
    assert all(r.pure for r in cda.restrictions)
    assert sorted(cda.top_rows) == [4, 5, 6, 7]  # the rows of c' (the chain tops)


def test_robot_restrictions_are_c_and_J_dq(robot):
    """phi = [c; J dq], checked against the numpy kinematics at random states."""
    model, cda, _ = robot
    arms = model.params.arms
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = np.r_[nominal_state(model.params)[:6] + 0.2 * rng.standard_normal(6),
                  rng.standard_normal(6)]
        q, dq = x[:6], x[6:]
        tips = kin.tips(arms, q)
        expected = np.r_[(tips[:-1] - tips[-1]).ravel(), hand_constraint_jacobian(arms, q) @ dq]
        # one evaluation of trigonometric sums of O(0.5 m): round-off
        np.testing.assert_allclose(evaluate(cda, cda.phi, x).ravel(), expected,
                                   rtol=0, atol=1e-14)


def test_robot_MB1_is_J_Minv_JT(robot):
    """M_B1 = J M^-1 J^T (4x4, regular), M_B2 = J M^-1 G_tau, against a numpy solve."""
    model, cda, _ = robot
    params = model.params
    top = list(cda.top_rows)
    rng = np.random.default_rng(2)
    for x in states_on_N(params, rng, 4):
        q = x[:6]
        J = hand_constraint_jacobian(params.arms, q)
        M = hand_mass_matrix(params, q)
        G_tau = np.zeros((6, 3))
        G_tau[0::2, :] = np.eye(3)
        mb = evaluate(cda, cda.MB, x)
        # the rows of c (level 0) do not see the inputs at all
        np.testing.assert_array_equal(mb[:4], 0.0)
        mb1, mb2 = mb[top, :4], mb[top, 4:]
        expected_1 = J @ np.linalg.solve(M, J.T)
        expected_2 = J @ np.linalg.solve(M, G_tau)
        # two solves of a matrix with condition ~1e2: relative round-off ~1e-14
        scale = np.abs(expected_1).max()
        np.testing.assert_allclose(mb1, expected_1, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(mb2, expected_2, rtol=0, atol=1e-12 * scale)
        assert np.linalg.matrix_rank(mb1) == 4
        assert np.all(np.linalg.eigvalsh(0.5 * (mb1 + mb1.T)) > 0)  # SPD: M^-1 is


@pytest.mark.parametrize(("n_arms", "state_dim"), [(2, 8), (4, 16)])
def test_robot_other_arm_counts(n_arms, state_dim):
    """Any number of arms: 2 (n-1) constraints, restrictions c and c', so
    dim N = 4 n - 4 (n - 1) = 4 (the TCP's position and velocity)."""
    _, cda, _ = analyze_robot(default_parameters(n_arms))
    nc = 2 * (n_arms - 1)
    assert cda.system.state_dim == state_dim
    assert [st.rank_MB for st in cda.steps] == [None, 0, nc]
    assert cda.k_star == 2
    assert cda.n_restrictions == 2 * nc
    assert cda.manifold_dim == 4
    assert cda.free_inputs == n_arms


def test_robot_report_matches_contract(robot):
    _, cda, _ = robot
    rep = cda.report()
    expected = {"state_dim": 12, "n_constraints": 4, "n_fictitious_inputs": 4, "n_inputs": 3,
                "k_star": 2, "n_restrictions": 8, "manifold_dim": 4, "dof": 2, "regular": True}
    assert {k: rep[k] for k in expected} == expected
    assert [s["rank_MB"] for s in rep["steps"]] == [None, 0, 4]
    assert [s["n_new_restrictions"] for s in rep["steps"]] == [4, 4, 0]


@pytest.mark.parametrize("rate_spread", [0.0, None], ids=["no-spread", "angles-only"])
def test_robot_at_rest_without_rate_spread(rate_spread):
    """At rest c' = J dq is zero at every sample point when the rates are not spread, yet
    it does not vanish on N^0 (its gradient [dJ/dq dq, J] is not in the span of
    dc = [J, 0]); the algorithm must still find the 4 level-1 restrictions, k* = 2,
    dim N = 4 (the hand result of test_robot_steps_ranks_and_dimensions)."""
    model = build_robot(default_parameters(3))
    spread = 0.0 if rate_spread == 0.0 else np.r_[np.full(6, 0.05), np.zeros(6)]
    cda = constraint_dynamics(model.system, nominal_state(model.params), spread=spread)
    assert [st.rank_MB for st in cda.steps] == [None, 0, 4]
    assert (cda.k_star, cda.manifold_dim) == (2, 4)


# ----------------------------------------------------------------- singular robot
def singular_five_bar():
    """A five-bar with bases (0, 0) and (0.5, 0) and the TCP at (0.6, 0).

    Arm 1 is stretched along +x (q11 = q12 = 0, tip 0.25 + 0.35 = 0.6) and arm 2
    folded on the same line (q21 = pi, q22 = 0: tip 0.5 - 0.25 + 0.35 = 0.6).  Both
    arm Jacobians then have a zero x-row (-l sin 0 = -l sin pi = 0), so
    J = [J_1, -J_2] has rank 1 < 2: a force along e_x goes to the ground through
    both arms without doing work.  A regular home (0.25, 0.25) keeps the
    parameters valid.
    """
    arms = (
        ArmParameters(base=(0.0, 0.0), lengths=(0.25, 0.35), masses=(1.2, 0.6)),
        ArmParameters(base=(0.5, 0.0), lengths=(0.25, 0.35), masses=(1.2, 0.6)),
    )
    params = RobotParameters(arms=arms, tcp_mass=0.5, home=(0.25, 0.25))
    x0 = np.array([0.0, 0.0, math.pi, 0.0, 0.0, 0.0, 0.0, 0.0])
    return params, x0


def test_singular_configuration_raises_at_step_0():
    params, x0 = singular_five_bar()
    model = build_robot(params)
    np.testing.assert_allclose(model.evaluate("c", x0), 0.0, atol=1e-15)  # consistent
    assert np.linalg.matrix_rank(hand_constraint_jacobian(params.arms, x0[:4])) == 1
    with pytest.raises(RankConditionError) as exc:
        constraint_dynamics(model.system, x0, spread=0.0, n_points=2)
    err = exc.value
    assert err.step == 0
    assert err.what == "rank dc/dx"
    assert (err.rank, err.expected) == (1, 2)
    np.testing.assert_allclose(err.point, x0, atol=1e-12)
    assert "step 0" in str(err)


def test_one_stretched_arm_of_the_redundant_robot_is_regular():
    """Hand derivation: with arm 1 stretched only J_1 is singular; [0; J_2] and
    [-J_3; -J_3] still span R^4, so J (and J M^-1 J^T) keeps rank 4 and the
    algorithm must not report a singularity (k* = 2, dim N = 4)."""
    params = default_parameters(3)
    tcp = 0.6 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    q = np.r_[math.radians(30), math.radians(30),
              kin.inverse_kinematics(params.arms[1:], tcp)]
    np.testing.assert_allclose(kin.tips(params.arms, q), np.tile(tcp, (3, 1)), atol=1e-14)
    assert np.linalg.matrix_rank(hand_constraint_jacobian(params.arms, q)) == 4
    model = build_robot(params)
    # angles exactly at the stretched configuration (the step-0 points), rates spread: at
    # rest only, c' = J dq would vanish at every sample point and hide the level-1 restrictions
    spread = np.r_[np.zeros(6), np.full(6, 0.5)]
    cda = constraint_dynamics(model.system, np.r_[q, np.zeros(6)], spread=spread, n_points=3)
    assert (cda.k_star, cda.manifold_dim) == (2, 4)
    assert [st.rank_MB for st in cda.steps] == [None, 0, 4]
    coupling_feedback(cda)  # M_B1 regular: no error


# ----------------------------------------------------------------- the pendulum
M_P, L_P, G_P = 2.0, 1.5, 9.81


@pytest.fixture(scope="module")
def pendulum_cda():
    system = pendulum.pendulum_system(m=M_P, L=L_P, g=G_P)
    return constraint_dynamics(system, pendulum.consistent_state(0.3, 0.5, L_P), spread=0.1)


def test_pendulum_dimensions(pendulum_cda):
    """c = (x^2 + y^2 - L^2)/2 depends on position only: L_B c = 0, c' = x dx + y dy;
    lambda reaches c'' with L_lambda c' = -(x^2 + y^2)/m != 0 (rank 1): k* = 2,
    dim N = 4 - 2 = 2 (one degree of freedom), no free input (p = 0)."""
    cda = pendulum_cda
    assert [st.rank_MB for st in cda.steps] == [None, 0, 1]
    assert [st.n_new_restrictions for st in cda.steps] == [1, 1, 0]
    assert cda.k_star == 2
    assert (cda.manifold_dim, cda.system.state_dim) == (2, 4)
    assert cda.dof == 1
    assert cda.free_inputs == 0


def test_pendulum_lie_derivatives(pendulum_cda):
    cda = pendulum_cda
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, y, dx, dy = rng.standard_normal(4)
        state = np.array([x, y, dx, dy])
        phi = evaluate(cda, cda.phi, state).ravel()
        np.testing.assert_allclose(phi, [(x * x + y * y - L_P**2) / 2, x * dx + y * dy],
                                   rtol=1e-14, atol=1e-14)
        # L_a c' = dx^2 + dy^2 - g y,  L_lambda c' = -(x^2 + y^2) / m
        np.testing.assert_allclose(evaluate(cda, cda.Ma, state).ravel()[1],
                                   dx * dx + dy * dy - G_P * y, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(evaluate(cda, cda.MB, state)[1, 0],
                                   -(x * x + y * y) / M_P, rtol=1e-14)


def test_pendulum_at_rest_at_the_bottom_without_spread():
    """The same hand result from the single (special) point x0 = (0, -L, 0, 0)."""
    system = pendulum.pendulum_system(m=M_P, L=L_P, g=G_P)
    cda = constraint_dynamics(system, [0.0, -L_P, 0.0, 0.0], spread=0.0)
    assert (cda.k_star, cda.manifold_dim) == (2, 2)


def test_pendulum_example_main(capsys):
    pendulum.main()
    out = capsys.readouterr().out
    # hand values from test_pendulum_dimensions
    assert "k* = 2" in out and "dim N = 2 in 4" in out


# ----------------------------------------------------------------- the linear chain
@pytest.mark.parametrize("n", [4, 5, 7])
def test_linear_chain_deep_restriction(n):
    """Hand derivation (closedchain.examples.linear_chain): c = x1, c' = x2, c'' = x3
    and lambda, u enter x3' only, so

    step 0: phi = x1;
    step 1: M_B = [0 0] (rank 0), psi = x2 -> new restriction x2;
    step 2: M_B = 0 (rank 0), psi = (x2, x3); x2 = 0 on N^1, x3 new;
    step 3: row x3 of M_B = [1 1] (rank 1), psi = (x2, x3) = 0 on N^2: k* = 3,

    ranks (-, 0, 0, 1), new restrictions (1, 1, 1, 0), dim N = n - 3, 2 - 1 = 1 free input.
    """
    system = linear_chain.linear_chain_system(n)
    cda = constraint_dynamics(system, np.zeros(n), spread=1.0)
    assert [st.rank_MB for st in cda.steps] == [None, 0, 0, 1]
    assert [st.n_new_restrictions for st in cda.steps] == [1, 1, 1, 0]
    assert cda.k_star == 3
    assert cda.manifold_dim == n - 3
    assert cda.free_inputs == 1
    assert [r.level for r in cda.restrictions] == [0, 1, 2]
    x = np.random.default_rng(4).standard_normal(n)
    np.testing.assert_allclose(evaluate(cda, cda.phi, x).ravel(), x[:3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(evaluate(cda, cda.MB, x), [[0, 0], [0, 0], [1, 1]], atol=0)


def test_linear_chain_feedback_places_three_poles():
    """With poles (-1, -2, -3) the closed loop must give c''' + 6 c'' + 11 c' + 6 c = 0.

    The closed loop is linear, x' = A_cl x + B_cl u; c^(k) = e1^T A_cl^k x, so the
    identity is e1^T (A_cl^3 + 6 A_cl^2 + 11 A_cl + 6 I) = 0 and e1^T A_cl^k B_cl = 0
    for k < 3 (u does not disturb c).  On N (x1 = x2 = x3 = 0) the rod-like force is
    lambda = -(x4 + u), which holds x3' = x4 + lambda + u at 0.
    """
    n = 5
    cda = constraint_dynamics(linear_chain.linear_chain_system(n), np.zeros(n), spread=1.0)
    fb = coupling_feedback(cda, poles=(-1.0, -2.0, -3.0))
    A_cl = np.column_stack([fb.vector_field(e, [0.0]) for e in np.eye(n)])
    B_cl = fb.vector_field(np.zeros(n), [1.0])
    e1 = np.eye(n)[0]
    char = np.linalg.matrix_power(A_cl, 3) + 6 * A_cl @ A_cl + 11 * A_cl + 6 * np.eye(n)
    np.testing.assert_allclose(e1 @ char, 0.0, atol=1e-12)  # integer arithmetic, exact
    for k in range(3):
        assert e1 @ np.linalg.matrix_power(A_cl, k) @ B_cl == pytest.approx(0.0, abs=1e-14)
    rng = np.random.default_rng(5)
    x = np.r_[0.0, 0.0, 0.0, rng.standard_normal(n - 3)]
    u = rng.standard_normal(1)
    assert fb.joint_forces(x, u)[0] == pytest.approx(-(x[3] + u[0]), abs=1e-14)


def test_linear_chain_example_main(capsys):
    linear_chain.main()
    out = capsys.readouterr().out
    assert "k* = 3" in out and "dim N = 2 in 5" in out


# ----------------------------------------------------------------- irregular cases
def _pendulum_without_rod(with_radial_input: bool) -> InputAffineSystem:
    x, y, dx, dy = sp.symbols("x y dx dy", real=True)
    a = sp.Matrix([dx, dy, 0, -G_P])
    b1 = sp.Matrix([0, 0, -x / M_P, -y / M_P]) if with_radial_input else sp.zeros(4, 0)
    c = sp.Matrix([(x**2 + y**2 - L_P**2) / 2])
    return InputAffineSystem.from_sympy([x, y, dx, dy], a, sp.zeros(4, 1), b1, c,
                                        name="pendulum, lambda column zeroed")


def test_fictitious_input_that_cannot_act_raises_in_the_algorithm():
    """The pendulum with its lambda column zeroed (and no other input) is a particle in
    free fall that should stay on the circle.  By hand, with B = 0:

    step 1: psi = c' = x dx + y dy (new);  step 2: psi_2 = c'' = v^2 - g y (new);
    step 3: L_a (v^2 - g y) = -3 g dy (new);  N^3 = {c = c' = 0, v^2 = g y, dy = 0}
    consists of isolated points, among them (L, 0, 0, 0);
    step 4: L_a (-3 g dy) = 3 g^2 != 0 on N^3 with zero gradient: no admissible state,
    so the algorithm must raise at step 4 (what = "rank psi") at (L, 0, 0, 0).
    """
    system = _pendulum_without_rod(False)
    with pytest.raises(RankConditionError) as exc:
        constraint_dynamics(system, [L_P, 0.0, 0.0, 0.0], spread=1e-3)
    err = exc.value
    assert err.step == 4
    assert err.what == "rank psi"
    np.testing.assert_allclose(err.point, [L_P, 0.0, 0.0, 0.0], atol=1e-9)
    assert f"{3 * G_P**2:.3g}" in str(err)  # |psi_4| = 3 g^2 = 289


def test_fictitious_input_that_cannot_act_raises_in_the_feedback():
    """lambda column zeroed, but a true radial input u can hold the constraint: the
    algorithm succeeds as for the pendulum (k* = 2, dim N = 2, rank M_B = 1 from u),
    but M_B1 = L_lambda c' = 0, so the original dynamics cannot be recovered:
    coupling_feedback must raise at step k* = 2 (what = "rank M_B1", rank 0 of 1)."""
    system = _pendulum_without_rod(True)
    cda = constraint_dynamics(system, pendulum.consistent_state(0.3, 0.0, L_P), spread=0.1)
    assert ([st.rank_MB for st in cda.steps], cda.k_star, cda.manifold_dim) == (
        [None, 0, 1], 2, 2)
    with pytest.raises(RankConditionError) as exc:
        coupling_feedback(cda)
    err = exc.value
    assert (err.step, err.what, err.rank, err.expected) == (2, "rank M_B1", 0, 1)


def test_projecting_many_points_at_once_is_projecting_each():
    """``_project_many`` (one mapped evaluation per Gauss-Newton iteration) against
    ``_project`` point by point: the same points bit for bit, None exactly where the
    single projection fails (here at the circle's centre, where the Jacobian vanishes,
    and at a point where phi is not finite)."""
    import casadi as ca

    from closedchain.cda.algorithm import _project, _project_many
    from closedchain.errors import RankConditionError

    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 1)
    phi = ca.vertcat(x[0] ** 2 + x[1] ** 2 - p[0] ** 2, x[2] - ca.sqrt(x[0]))
    phi_f = ca.Function("phi", [x, p], [phi])
    jac_f = ca.Function("dphi", [x, p], [ca.jacobian(phi, x)])
    rng = np.random.default_rng(5)
    pts = [rng.normal(size=3) + np.array([1.5, 0.0, 0.0]) for _ in range(5)]
    pts += [np.zeros(3), np.array([-3.0, 0.1, 0.0])]  # no step at 0; sqrt(-3) is NaN
    pv = np.array([0.8])
    got = _project_many(phi_f, jac_f, pts, pv)
    for start, many in zip(pts, got, strict=True):
        try:
            one = _project(phi_f, jac_f, start, pv, 1)
        except RankConditionError:
            one = None
        if one is None:
            assert many is None
        else:
            assert many is not None and np.array_equal(many, one)
    assert got[5] is None and sum(g is not None for g in got) >= 4
