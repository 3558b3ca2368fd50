"""Tests of the robot's model (paper §2, eqs. 1-14) against independent values.

Independent sources: the hand-derived two-link equations of motion (written
out below from the kinetic energy, eq. 4), the power balance of the
unconstrained arms, finite differences, the numpy kinematics of
``closedchain.model.kinematics`` and a cold build in a fresh process.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from closedchain.errors import KinematicsError, ModelError
from closedchain.model import kinematics as kin
from closedchain.model.robot import build_robot
from closedchain.params import ArmParameters, RobotParameters, default_parameters

SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.fixture(scope="module")
def models():
    """The default robot with 2, 3 and 4 arms."""
    return {n: build_robot(default_parameters(n)) for n in (2, 3, 4)}


@pytest.fixture(scope="module")
def odd_model():
    """A 3-arm robot whose arms all differ (lengths, masses, inertias), m_e = 0.9."""
    arms = (
        ArmParameters(base=(0.0, 0.0), lengths=(0.25, 0.35), masses=(1.2, 0.6)),
        ArmParameters(base=(0.6, 0.05), lengths=(0.3, 0.33), masses=(0.9, 0.4),
                      inertias=(0.011, 0.0042)),
        ArmParameters(base=(0.25, 0.55), lengths=(0.22, 0.4), masses=(1.5, 0.7), elbow=-1),
    )
    return build_robot(RobotParameters(arms=arms, tcp_mass=0.9, home=(0.3, 0.2)))


# ----------------------------------------------------------------- hand formulas
def hand_arm(arm: ArmParameters, me: float, q1, q2, dq1=0.0, dq2=0.0):
    """One arm's M, C, G_F, G_tau written out by hand from T (eq. 4).

    With k = l1 l2 (m2/2 + me):  T = 1/2 M11 dq1^2 + k cos(q1-q2) dq1 dq2 + 1/2 M22 dq2^2,
    M11 = Th1 + l1^2 (m1/4 + m2 + me), M22 = Th2 + l2^2 (m2/4 + me), and Lagrange's
    equations give C = k sin(q1-q2) [dq2^2, -dq1^2].  The tip force enters through
    the tip Jacobian's transpose, the drive torque through the first link only.
    """
    l1, l2 = arm.lengths
    m1, m2 = arm.masses
    th1, th2 = arm.inertias
    k = l1 * l2 * (m2 / 2 + me)
    M = np.array(
        [
            [th1 + l1**2 * (m1 / 4 + m2 + me), k * math.cos(q1 - q2)],
            [k * math.cos(q1 - q2), th2 + l2**2 * (m2 / 4 + me)],
        ]
    )
    C = k * math.sin(q1 - q2) * np.array([dq2**2, -(dq1**2)])
    G_F = kin.arm_jacobian(arm, q1, q2).T
    G_tau = np.array([1.0, 0.0])
    return M, C, G_F, G_tau


def random_state(n_coords: int, rng: np.random.Generator) -> np.ndarray:
    """Any angles (the unconstrained arms are defined everywhere) and rates ~ 1 rad/s."""
    return np.r_[rng.uniform(-math.pi, math.pi, n_coords), rng.standard_normal(n_coords)]


# ----------------------------------------------------------------- mass matrix
@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_mass_matrix_symmetric_positive_definite(models, n_arms):
    model = models[n_arms]
    rng = np.random.default_rng(n_arms)
    for _ in range(20):
        x = random_state(2 * n_arms, rng)
        M = model.evaluate("M", x)
        assert M.shape == (2 * n_arms, 2 * n_arms)
        # symmetric to round-off: each entry is one sum of O(1e-1) products
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15 * np.abs(M).max())
        eig = np.linalg.eigvalsh(M)
        # each 2x2 block's determinant is >= Th1*Th2 + ... > 0; the smallest eigenvalue of
        # the default arm is ~3e-3 kg m^2, far from zero
        assert eig.min() > 1e-3, eig


def test_mass_matrix_blocks_against_hand_formula(odd_model):
    model = odd_model
    params = model.params
    me = params.tcp_mass / params.n_arms
    rng = np.random.default_rng(7)
    for _ in range(10):
        x = random_state(6, rng)
        M = model.evaluate("M", x)
        for i, arm in enumerate(params.arms):
            rows = slice(2 * i, 2 * i + 2)
            M_hand, _, _, _ = hand_arm(arm, me, x[2 * i], x[2 * i + 1])
            # symbolic vs hand arithmetic: a few ulps of entries ~ 0.05 kg m^2
            np.testing.assert_allclose(M[rows, rows], M_hand, rtol=1e-13, atol=1e-16)
            off = np.delete(M[rows], np.s_[2 * i : 2 * i + 2], axis=1)
            assert np.all(off == 0.0), "M must be block diagonal, one block per arm"


def test_coriolis_and_input_matrices_against_hand_formula(odd_model):
    model = odd_model
    params = model.params
    me = params.tcp_mass / params.n_arms
    rng = np.random.default_rng(8)
    for _ in range(10):
        x = random_state(6, rng)
        q, dq = x[:6], x[6:]
        C = model.evaluate("C", x)
        G_F = model.evaluate("G_F", x)
        G_tau = model.evaluate("G_tau", x)
        assert G_F.shape == (6, 4) and G_tau.shape == (6, 3)
        for i, arm in enumerate(params.arms):
            rows = slice(2 * i, 2 * i + 2)
            _, C_hand, gf_hand, gt_hand = hand_arm(arm, me, q[2 * i], q[2 * i + 1],
                                                  dq[2 * i], dq[2 * i + 1])
            # same arithmetic in another order: round-off of O(0.1) numbers
            np.testing.assert_allclose(C[rows], C_hand, rtol=1e-12, atol=1e-15)
            # Newton's third law: F_3 = -F_1 - F_2 acts on arm 3's tip
            expect_f = np.zeros((2, 4))
            if i < 2:
                expect_f[:, 2 * i : 2 * i + 2] = gf_hand
            else:
                expect_f[:, 0:2] = expect_f[:, 2:4] = -gf_hand
            np.testing.assert_allclose(G_F[rows], expect_f, rtol=0, atol=1e-15)
            expect_t = np.zeros((2, 3))
            expect_t[:, i] = gt_hand
            np.testing.assert_array_equal(G_tau[rows], expect_t)


def test_kinetic_energy_is_quadratic_form_of_M(models):
    model = models[3]
    rng = np.random.default_rng(9)
    for _ in range(10):
        x = random_state(6, rng)
        dq = x[6:]
        T = float(model.evaluate("T", x)[0])
        # two evaluations of the same O(1) quantity: round-off
        assert T == pytest.approx(0.5 * dq @ model.evaluate("M", x) @ dq, rel=1e-13)


# ----------------------------------------------------------------- power balance
@pytest.mark.parametrize("n_arms", [2, 3])
def test_power_balance_of_unconstrained_arms(models, n_arms):
    """dT/dt = dq^T (G_F F + G_tau tau): checks C against M (no potential energy).

    The stacked arms M q'' + C = G_F F + G_tau tau are integrated with constant
    random F and tau; the state is augmented with the work W' = dq^T (G_F F + G_tau tau).
    """
    model = models[n_arms]
    n = 2 * n_arms
    rng = np.random.default_rng(100 + n_arms)
    F = rng.standard_normal(2 * (n_arms - 1))
    tau = 0.2 * rng.standard_normal(n_arms)
    f = {k: model.numeric[k] for k in ("M", "C", "G_F", "G_tau")}
    p = model.system.p_value

    def rhs(t, z):
        x = z[:-1]
        M, C, gf, gt = (np.array(f[k](x, p)) for k in ("M", "C", "G_F", "G_tau"))
        Q = gf @ F + gt @ tau
        ddq = np.linalg.solve(M, Q - C.ravel())
        dq = x[n:]
        return np.r_[dq, ddq, dq @ Q]

    x0 = np.r_[rng.uniform(-math.pi, math.pi, n), 0.5 * rng.standard_normal(n)]
    sol = solve_ivp(rhs, (0.0, 0.5), np.r_[x0, 0.0], method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    T0 = float(model.evaluate("T", x0)[0])
    T1 = float(model.evaluate("T", sol.y[:-1, -1])[0])
    work = sol.y[-1, -1]
    assert abs(T1 - T0) > 0.1 * T0, "the test needs the forces to change T markedly"
    # DOP853 at rtol 1e-11 over ~hundreds of steps: global error well below 1e-8
    assert abs((T1 - T0) - work) <= 1e-8 * abs(T1 - T0)


# ----------------------------------------------------------------- constraints
@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_constraints_against_numpy_kinematics(models, n_arms):
    model = models[n_arms]
    arms = model.params.arms
    rng = np.random.default_rng(20 + n_arms)
    for _ in range(5):
        x = random_state(2 * n_arms, rng)
        tips = kin.tips(arms, x[: 2 * n_arms])
        expected = (tips[:-1] - tips[-1]).ravel()  # c = [r_1e - r_ne; ...] (eq. 10)
        np.testing.assert_allclose(model.evaluate("c", x), expected, rtol=0, atol=1e-15)
        np.testing.assert_allclose(model.evaluate("tips", x), tips.ravel(), rtol=0, atol=1e-15)


@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_constraint_jacobian_finite_differences_and_G_F(models, n_arms):
    model = models[n_arms]
    n = 2 * n_arms
    rng = np.random.default_rng(30 + n_arms)
    h = 1e-6
    for _ in range(5):
        x = random_state(n, rng)
        J = model.evaluate("J", x)
        assert J.shape == (2 * (n_arms - 1), n)
        fd = np.empty_like(J)
        for j in range(n):
            e = np.zeros(2 * n)
            e[j] = h
            fd[:, j] = (model.evaluate("c", x + e) - model.evaluate("c", x - e)) / (2 * h)
        # central differences: truncation h^2 |c'''| / 6 ~ 1e-13, round-off eps |c| / h ~ 1e-10
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-9)
        # G_F = J^T for this robot (virtual work of the tip forces), to round-off
        np.testing.assert_allclose(model.evaluate("G_F", x), J.T, rtol=0, atol=1e-15)


# ----------------------------------------------------------------- dimensions
@pytest.mark.parametrize(
    ("n_arms", "state", "constraints", "fictitious", "inputs"),
    [(2, 8, 2, 2, 2), (3, 12, 4, 4, 3), (4, 16, 6, 6, 4)],
)
def test_assembled_dimensions(models, n_arms, state, constraints, fictitious, inputs):
    s = models[n_arms].system
    assert s.state_dim == state
    assert s.n_constraints == constraints
    assert s.n_fictitious == fictitious
    assert s.n_inputs == inputs
    assert s.n_coordinates == 2 * n_arms
    assert s.B.shape == (state, fictitious + inputs)
    assert s.a.shape == (state, 1)
    assert len(s.state_names) == state and s.state_names[0] == "q11"
    assert s.fictitious_names[-1] == f"F{n_arms - 1}y"


def test_state_space_form_matches_equations_of_motion(models):
    """a, B of eqs. (11)/(17) against the numpy solve of M ddq = G_F F + G_tau tau - C."""
    model = models[3]
    s = model.system
    rng = np.random.default_rng(11)
    x = random_state(6, rng)
    F, tau = rng.standard_normal(4), rng.standard_normal(3)
    ev = s.evaluate(x)
    xdot = ev["a"] + ev["B"] @ np.r_[F, tau]
    M, C = model.evaluate("M", x), model.evaluate("C", x)
    Q = model.evaluate("G_F", x) @ F + model.evaluate("G_tau", x) @ tau
    np.testing.assert_array_equal(xdot[:6], x[6:])
    # two linear solves of a well-conditioned 2x2 block: round-off
    np.testing.assert_allclose(xdot[6:], np.linalg.solve(M, Q - C), rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------- kinematics
@pytest.mark.parametrize("elbow", [1, -1])
def test_arm_inverse_kinematics_round_trip(elbow):
    arm = ArmParameters(base=(0.1, -0.2), lengths=(0.25, 0.35), masses=(1.0, 1.0), elbow=elbow)
    rng = np.random.default_rng(40)
    for _ in range(50):
        rho = rng.uniform(0.12, 0.58)  # strictly inside |l1 - l2| = 0.1 < rho < l1 + l2 = 0.6
        phi = rng.uniform(-math.pi, math.pi)
        point = np.array(arm.base) + rho * np.array([math.cos(phi), math.sin(phi)])
        q1, q2 = kin.arm_inverse_kinematics(arm, point)
        # closed-form solution away from the boundary: a few ulps of 0.6 m
        np.testing.assert_allclose(kin.tip_position(arm, q1, q2), point, rtol=0, atol=1e-14)
        assert np.sign(math.sin(q2 - q1)) == elbow


@pytest.mark.parametrize("elbow", [1, -1])
def test_forward_kinematics_round_trip(elbow):
    base = default_parameters(3)
    arms = tuple(
        ArmParameters(base=a.base, lengths=a.lengths, masses=a.masses, elbow=elbow)
        for a in base.arms
    )
    rng = np.random.default_rng(41)
    home = np.array(base.home_position)
    for _ in range(20):
        point = home + rng.uniform(-0.08, 0.08, 2)
        q = kin.inverse_kinematics(arms, point)
        assert np.all(np.sign(np.sin(q[1::2] - q[0::2])) == elbow)
        # all tips meet: the closure constraints hold
        np.testing.assert_allclose(kin.tips(arms, q), np.tile(point, (3, 1)), rtol=0, atol=1e-14)
        # Gauss-Newton to a step of 1e-15 m on a well-conditioned 3x2 problem
        np.testing.assert_allclose(kin.forward_kinematics(arms, q[0::2]), point,
                                   rtol=0, atol=1e-12)


def test_forward_kinematics_two_arms_with_guess():
    arms = default_parameters(2).arms
    point = np.array([0.33, 0.27])
    q = kin.inverse_kinematics(arms, point)
    # two circles meet twice: the guess picks the branch
    p = kin.forward_kinematics(arms, q[0::2], guess=point + 0.02)
    np.testing.assert_allclose(p, point, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "rho",
    [0.61, 0.6, 0.1, 0.05, 0.0],
    ids=["beyond-reach", "stretched", "folded", "inside-inner-circle", "at-base"],
)
def test_unreachable_or_singular_point_raises(rho):
    arm = ArmParameters(base=(0.0, 0.0), lengths=(0.25, 0.35), masses=(1.0, 1.0))
    point = (rho * math.cos(0.4), rho * math.sin(0.4))
    with pytest.raises(KinematicsError) as exc:
        kin.arm_inverse_kinematics(arm, point, where=" (test point)")
    assert isinstance(exc.value, ModelError) and isinstance(exc.value, ValueError)
    assert "(test point)" in str(exc.value)


def test_inverse_kinematics_names_the_arm_that_cannot_reach():
    arms = default_parameters(3).arms
    # 0.55 m from A1 and A2 is fine, but A3 = (0.3, 0.52) is 0.7 m away
    point = (0.3, -0.18)
    with pytest.raises(KinematicsError, match=r"arm 3"):
        kin.inverse_kinematics(arms, point)


def test_forward_kinematics_incompatible_angles_raise():
    arms = default_parameters(3).arms
    q = kin.inverse_kinematics(arms, default_parameters(3).home_position)
    q_active = q[0::2] + np.array([0.0, 0.0, 0.2])  # arm 3 turned: tips cannot meet
    with pytest.raises(KinematicsError, match="not compatible"):
        kin.forward_kinematics(arms, q_active)


# ----------------------------------------------------------------- cache
_DUMP = """
import json, sys
import numpy as np
from closedchain.model.robot import build_robot
from closedchain.params import default_parameters
xs = [np.array([float.fromhex(v) for v in x]) for x in json.loads(sys.stdin.read())]
m = build_robot(default_parameters(3))
out = {k: [[float(v).hex() for v in np.ravel(m.evaluate(k, x))] for x in xs]
       for k in ("M", "C", "G_F", "G_tau", "c", "J", "tips", "T")}
print(json.dumps({"hit": m.cache_hit, "values": out}))
"""


def _values(model, xs):
    return {
        k: [[float(v).hex() for v in np.ravel(model.evaluate(k, x))] for x in xs]
        for k in ("M", "C", "G_F", "G_tau", "c", "J", "tips", "T")
    }


def test_warm_build_is_bit_identical_to_cold_build(tmp_path, monkeypatch):
    rng = np.random.default_rng(50)
    xs = [random_state(6, rng) for _ in range(4)]
    # cold: a fresh process that derives the arm with sympy and uses no cache at all
    env = {**os.environ, "PYTHONPATH": str(SRC), "CLOSEDCHAIN_NO_CACHE": "1",
           "CLOSEDCHAIN_CACHE": str(tmp_path / "unused")}
    proc = subprocess.run(
        [sys.executable, "-c", _DUMP],
        input=json.dumps([[float(v).hex() for v in x] for x in xs]),
        capture_output=True, text=True, env=env, timeout=120, check=True,
    )
    cold = json.loads(proc.stdout)
    assert cold["hit"] is False
    # in this process: an empty cache (miss, written), then a warm build (hit)
    monkeypatch.delenv("CLOSEDCHAIN_NO_CACHE", raising=False)
    monkeypatch.setenv("CLOSEDCHAIN_CACHE", str(tmp_path / "cache"))
    first = build_robot(default_parameters(3))
    warm = build_robot(default_parameters(3))
    assert first.cache_hit is False
    assert warm.cache_hit is True
    assert any(p.name.startswith("arm-") for p in (tmp_path / "cache").iterdir())
    assert _values(first, xs) == cold["values"]
    assert _values(warm, xs) == cold["values"]


def test_damaged_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    """A truncated cache file is not fatal: the arm is derived again, same numbers."""
    from closedchain.model.robot import arm_function

    monkeypatch.setenv("CLOSEDCHAIN_CACHE", str(tmp_path))
    fun, _ = arm_function()
    (entry,) = tmp_path.glob("arm-*.txt")
    entry.write_text(entry.read_text()[:100])
    fun2, hit = arm_function()
    assert hit is False
    args = [np.array([0.3, 1.1]), np.array([0.5, -0.2]), np.linspace(0.1, 0.9, 9)]
    for a, b in zip(fun.call(args), fun2.call(args), strict=True):
        np.testing.assert_array_equal(np.array(a), np.array(b))


@pytest.mark.parametrize("n_arms", [2, 3])
def test_symbolic_assembly_equals_numeric(n_arms):
    """The sympy assembly (eq. 9) and the compiled one agree at a random state: two
    construction paths (sympy block matrices vs. CasADi graphs) of the same model."""
    import sympy as sp

    from closedchain.model.robot import build_robot

    model = build_robot(default_parameters(n_arms))
    sym = model.symbolic()
    rng = np.random.default_rng(5)
    x = rng.standard_normal(4 * n_arms)
    subs = dict(sym["params"])
    subs.update(dict(zip(list(sym["q"]) + list(sym["dq"]), x, strict=True)))
    for key in ("M", "C", "G_F", "G_tau"):
        value = np.array(sym[key].subs(subs).evalf(), dtype=float)
        np.testing.assert_allclose(value.reshape(model.evaluate(key, x).shape),
                                   model.evaluate(key, x), rtol=1e-13, atol=1e-14)
    c = np.array(sym["constraints"].subs(subs).evalf(), dtype=float).ravel()
    np.testing.assert_allclose(c, model.evaluate("c", x), rtol=1e-13, atol=1e-14)
    assert sym["M"].shape == (2 * n_arms, 2 * n_arms)
    assert sp.Matrix(sym["G_F"]).shape == (2 * n_arms, 2 * (n_arms - 1))
