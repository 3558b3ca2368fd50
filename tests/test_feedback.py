"""Tests of the coupling feedback (paper §3.3-3.4, eqs. 19-26) against independent values.

Off N: every constraint residual must obey its linear error dynamics exactly
(an algebraic identity of the closed-loop vector field), with c, c' and c''
computed from the numpy kinematics and the closed-form second derivative of
the tips.  On N: the closed loop must reproduce the original DAE, solved here
as the saddle-point system [M -G_F; J 0] with the hand-formula M and C, and
the analytic Cartesian pendulum.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import null_space

from closedchain.analysis import analyze_robot, nominal_state
from closedchain.cda.algorithm import constraint_dynamics
from closedchain.examples import pendulum
from closedchain.feedback.coupling import characteristic_coefficients, coupling_feedback
from closedchain.model import kinematics as kin
from closedchain.params import ControllerParameters, RobotParameters, default_parameters


@pytest.fixture(scope="module")
def robots():
    """(model, cda, feedback) of the default robot with 2, 3 and 4 arms."""
    return {n: analyze_robot(default_parameters(n)) for n in (2, 3, 4)}


# ----------------------------------------------------------------- independent robot path
def hand_dynamics(params: RobotParameters, q: np.ndarray, dq: np.ndarray):
    """M, C (hand two-link formula, see tests/test_model.py), G_tau, the constraint
    Jacobian J and the velocity term h = (dJ/dt) dq of c'' = J q'' + h.

    For one arm, d^2 r_e/dt^2 = J_i q_i'' - [l1 cos q1 dq1^2 + l2 cos q2 dq2^2,
    l1 sin q1 dq1^2 + l2 sin q2 dq2^2], exactly.
    """
    arms = params.arms
    n_arms = len(arms)
    me = params.tcp_mass / n_arms
    n = 2 * n_arms
    M = np.zeros((n, n))
    C = np.zeros(n)
    G_tau = np.zeros((n, n_arms))
    jac, acc = [], []
    for i, arm in enumerate(arms):
        (l1, l2), (m1, m2), (th1, th2) = arm.lengths, arm.masses, arm.inertias
        q1, q2, d1, d2 = q[2 * i], q[2 * i + 1], dq[2 * i], dq[2 * i + 1]
        k = l1 * l2 * (m2 / 2 + me)
        M[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [
            [th1 + l1**2 * (m1 / 4 + m2 + me), k * math.cos(q1 - q2)],
            [k * math.cos(q1 - q2), th2 + l2**2 * (m2 / 4 + me)],
        ]
        C[2 * i : 2 * i + 2] = k * math.sin(q1 - q2) * np.array([d2**2, -(d1**2)])
        G_tau[2 * i, i] = 1.0
        jac.append(kin.arm_jacobian(arm, q1, q2))
        acc.append(-np.array([l1 * math.cos(q1) * d1**2 + l2 * math.cos(q2) * d2**2,
                              l1 * math.sin(q1) * d1**2 + l2 * math.sin(q2) * d2**2]))
    nc = 2 * (n_arms - 1)
    J = np.zeros((nc, n))
    h = np.zeros(nc)
    for i in range(n_arms - 1):
        J[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = jac[i]
        J[2 * i : 2 * i + 2, -2:] = -jac[-1]
        h[2 * i : 2 * i + 2] = acc[i] - acc[-1]
    return M, C, G_tau, J, h


def residual_derivatives(params, x, xdot):
    """c, c', c'' along the vector field xdot, from the numpy kinematics."""
    n = 2 * params.n_arms
    q, dq, ddq = x[:n], x[n:], xdot[n:]
    tips = kin.tips(params.arms, q)
    c = (tips[:-1] - tips[-1]).ravel()
    _, _, _, J, h = hand_dynamics(params, q, dq)
    return c, J @ dq, J @ ddq + h


def random_state_off_N(params, rng):
    n = 2 * params.n_arms
    q = nominal_state(params)[:n] + 0.1 * rng.standard_normal(n)
    return np.r_[q, rng.standard_normal(n)]


def random_state_on_N(params, rng):
    """Project a random state: q by Newton (minimum-norm steps) onto c(q) = 0, then
    dq in the null space of J (so c' = 0)."""
    n = 2 * params.n_arms
    q = nominal_state(params)[:n] + 0.05 * rng.standard_normal(n)
    for _ in range(50):
        tips = kin.tips(params.arms, q)
        c = (tips[:-1] - tips[-1]).ravel()
        if np.abs(c).max() < 1e-16:
            break
        _, _, _, J, _ = hand_dynamics(params, q, np.zeros(n))
        q = q - np.linalg.lstsq(J, c, rcond=None)[0]
    _, _, _, J, _ = hand_dynamics(params, q, np.zeros(n))
    dq = null_space(J) @ rng.standard_normal(n - J.shape[0])
    return np.r_[q, dq]


def assert_error_dynamics(params, fb, alpha1, alpha0, rng, n_states=10):
    """c'' + alpha1 c' + alpha0 c = 0 for the closed loop, to round-off."""
    n = 2 * params.n_arms
    for _ in range(n_states):
        x = random_state_off_N(params, rng)
        u = rng.standard_normal(params.n_arms)
        xdot = fb.vector_field(x, u)
        np.testing.assert_array_equal(xdot[:n], x[n:])
        c, dc, ddc = residual_derivatives(params, x, xdot)
        assert np.abs(c).max() > 1e-3  # really off N
        res = ddc + alpha1 * dc + alpha0 * c
        # an identity between terms of size up to ~1e2: round-off (seen: ~1e-14 relative)
        scale = np.abs(ddc) + alpha1 * np.abs(dc) + alpha0 * np.abs(c)
        assert np.all(np.abs(res) <= 1e-12 * scale), (res, scale)


# ----------------------------------------------------------------- robot: off N
@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_default_poles_error_dynamics_off_N(robots, n_arms):
    """Default poles -25, -25: c'' + 50 c' + 625 c = 0 (robot.md)."""
    model, _, fb = robots[n_arms]
    np.testing.assert_allclose(fb.alpha_value, np.tile([625.0, 50.0], 2 * (n_arms - 1)))
    assert_error_dynamics(model.params, fb, 50.0, 625.0, np.random.default_rng(n_arms))


@pytest.mark.parametrize(
    ("poles", "alpha1", "alpha0"),
    [((-10.0, -40.0), 50.0, 400.0), ((-30.0,), 60.0, 900.0), ((-3.0, -7.0), 10.0, 21.0)],
)
def test_other_poles_error_dynamics_off_N(robots, poles, alpha1, alpha0):
    """(s - p1)(s - p2) = s^2 + alpha1 s + alpha0, worked out by hand for each case."""
    model, cda, _ = robots[3]
    np.testing.assert_allclose(characteristic_coefficients(
        poles if len(poles) == 2 else poles * 2), [alpha0, alpha1])
    fb = coupling_feedback(cda, poles)
    assert_error_dynamics(model.params, fb, alpha1, alpha0, np.random.default_rng(11))


def test_poles_from_the_parameter_file():
    params = default_parameters(3).with_changes(
        controller=ControllerParameters(coupling_poles=(-10.0, -40.0)))
    model, _, fb = analyze_robot(params)
    assert fb.poles == ((-10.0, -40.0),) * 4
    assert_error_dynamics(model.params, fb, 50.0, 400.0, np.random.default_rng(12), 3)


# ----------------------------------------------------------------- robot: on N
@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_on_N_closed_loop_equals_saddle_point_DAE(robots, n_arms):
    """On N the closed loop is the original DAE: [M -G_F; J 0][q''; F] = [G_tau tau - C; -h],
    with G_F = J^T (virtual work of the tip forces; checked in tests/test_model.py)."""
    model, _, fb = robots[n_arms]
    params = model.params
    n = 2 * n_arms
    nc = 2 * (n_arms - 1)
    rng = np.random.default_rng(20 + n_arms)
    for _ in range(5):
        x = random_state_on_N(params, rng)
        q, dq = x[:n], x[n:]
        tau = rng.standard_normal(n_arms)
        M, C, G_tau, J, h = hand_dynamics(params, q, dq)
        assert np.abs(J @ dq).max() < 1e-14
        K = np.block([[M, -J.T], [J, np.zeros((nc, nc))]])
        sol = np.linalg.solve(K, np.r_[G_tau @ tau - C, -h])
        ddq, F = sol[:n], sol[n:]
        xdot = fb.vector_field(x, tau)
        # two solves of systems with condition ~10: round-off (seen: ~4e-14 relative)
        np.testing.assert_allclose(xdot[n:], ddq, rtol=0, atol=1e-12 * (1 + np.abs(ddq).max()))
        np.testing.assert_allclose(fb.joint_forces(x, tau), F,
                                   rtol=0, atol=1e-12 * (1 + np.abs(F).max()))


def test_joint_forces_drive_the_open_loop(robots):
    """x2 = r11 + f1 u is what the fictitious inputs are set to: a + B [x2; u] = closed loop."""
    model, _, fb = robots[3]
    rng = np.random.default_rng(30)
    for _ in range(3):
        x = random_state_off_N(model.params, rng)
        u = rng.standard_normal(3)
        ev = model.system.evaluate(x)
        open_loop = ev["a"] + ev["B"] @ np.r_[fb.joint_forces(x, u), u]
        np.testing.assert_allclose(fb.vector_field(x, u), open_loop, rtol=1e-12, atol=1e-10)


def test_prestress_is_internal_on_N(robots):
    """On N the map tau -> q'' has rank dof = 2, so for 3 arms one torque direction
    (the prestress, paper §3.5) changes the joint forces but not the motion."""
    model, _, fb = robots[3]
    params = model.params
    rng = np.random.default_rng(31)
    x = random_state_on_N(params, rng)
    M, _, G_tau, J, _ = hand_dynamics(params, x[:6], x[6:])
    # q'' depends on tau through P = (I - M^-1 J^T (J M^-1 J^T)^-1 J) M^-1 G_tau (6x3, rank 2)
    Minv = np.linalg.inv(M)
    P = (np.eye(6) - Minv @ J.T @ np.linalg.solve(J @ Minv @ J.T, J)) @ Minv @ G_tau
    tau_0 = null_space(P)
    assert tau_0.shape == (3, 1)
    tau = rng.standard_normal(3)
    d = fb.vector_field(x, tau + 5 * tau_0[:, 0]) - fb.vector_field(x, tau)
    assert np.abs(d).max() < 1e-10
    dF = fb.joint_forces(x, tau + 5 * tau_0[:, 0]) - fb.joint_forces(x, tau)
    assert np.abs(dF).max() > 1.0


# ----------------------------------------------------------------- pendulum
M_P, L_P, G_P = 2.0, 1.5, 9.81


@pytest.fixture(scope="module")
def pendulum_fb():
    system = pendulum.pendulum_system(m=M_P, L=L_P, g=G_P)
    cda = constraint_dynamics(system, pendulum.consistent_state(0.3, 0.5, L_P), spread=0.1)
    return coupling_feedback(cda)


def test_pendulum_on_N_is_the_analytic_pendulum(pendulum_fb):
    """On N: lambda L = m L omega^2 + m g cos(theta) (the rod's tension), x'' = -lambda x / m,
    y'' = -lambda y / m - g, and theta'' = -(g / L) sin(theta)."""
    rng = np.random.default_rng(40)
    for _ in range(10):
        theta, omega = rng.uniform(-3.0, 3.0), rng.uniform(-4.0, 4.0)
        x = pendulum.consistent_state(theta, omega, L_P)
        lam = M_P * (omega**2 + G_P * math.cos(theta) / L_P)
        # closed forms of O(10-100) numbers: round-off
        assert fb_force(pendulum_fb, x) == pytest.approx(lam, rel=1e-12, abs=1e-12)
        xdot = pendulum_fb.vector_field(x, np.zeros(0))
        expected = [x[2], x[3], -lam * x[0] / M_P, -lam * x[1] / M_P - G_P]
        np.testing.assert_allclose(xdot, expected, rtol=1e-12, atol=1e-11)
        theta_dd = (x[0] * xdot[3] - x[1] * xdot[2]) / L_P**2
        assert theta_dd == pytest.approx(-G_P / L_P * math.sin(theta), abs=1e-11)


def fb_force(fb, x):
    out = fb.joint_forces(x, np.zeros(0))
    assert out.shape == (1,)
    return float(out[0])


def test_pendulum_error_dynamics_off_N(pendulum_fb):
    rng = np.random.default_rng(41)
    for _ in range(10):
        x = rng.standard_normal(4)
        xdot = pendulum_fb.vector_field(x, np.zeros(0))
        c = (x[0] ** 2 + x[1] ** 2 - L_P**2) / 2
        dc = x[0] * x[2] + x[1] * x[3]
        ddc = x[2] ** 2 + x[3] ** 2 + x[0] * xdot[2] + x[1] * xdot[3]
        scale = abs(ddc) + 50 * abs(dc) + 625 * abs(c)
        assert abs(ddc + 50 * dc + 625 * c) <= 1e-12 * scale


def test_all_eight_coupling_poles_chain_after_chain(robots):
    """Eight distinct poles, two per constraint in order c1..c4: constraint k obeys
    c_k'' - (p1 + p2) c_k' + p1 p2 c_k = 0 with its own pair (worked out per pair)."""
    model, cda, _ = robots[3]
    poles = [-10.0, -20.0, -30.0, -40.0, -50.0, -60.0, -70.0, -80.0]
    fb = coupling_feedback(cda, poles)
    alpha1 = np.array([30.0, 70.0, 110.0, 150.0])
    alpha0 = np.array([200.0, 1200.0, 3000.0, 5600.0])
    rng = np.random.default_rng(8)
    for _ in range(5):
        x = random_state_off_N(model.params, rng)
        xdot = fb.vector_field(x, rng.standard_normal(3))
        c, dc, ddc = residual_derivatives(model.params, x, xdot)
        res = ddc + alpha1 * dc + alpha0 * c
        scale = np.abs(ddc) + alpha1 * np.abs(dc) + alpha0 * np.abs(c)
        assert np.all(np.abs(res) <= 1e-12 * scale), (res, scale)


@pytest.mark.parametrize("poles", [(1.0, 2.0), (-1.0, 3.0, -2.0, -4.0), ("x",)])
def test_every_form_of_a_pole_list_is_checked(poles):
    """One per level, all chains' poles in order, or anything: unstable or non-numeric
    poles are one SettingsError naming the key, whichever form the list has."""
    from closedchain.errors import SettingsError
    from closedchain.feedback.coupling import _split_poles

    with pytest.raises(SettingsError, match="tracking_poles"):
        _split_poles(poles, [2, 2], "tracking")
