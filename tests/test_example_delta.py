"""The Delta robot example against independent computations.

Hand derivation used throughout (numpy, no closedchain): with ``e_i`` the
radial unit vector at azimuth ``phi_i`` and ``n_z`` the vertical,

* elbow      ``E_i = R e_i + La (cos th_i e_i - sin th_i n_z)``,
  ``E_i' = La w_i (-sin th_i e_i - cos th_i n_z)``;
* platform joint point ``P_i = p + r e_i``, ``P_i' = v`` (pure translation);
* closure    ``c_i = |E_i - P_i|^2 - Lb^2``, ``c_i' = 2 (E_i - P_i) . (E_i' - v)``;
* energy     ``T = 1/2 sum (ma La^2/3 + mb/2 La^2) w_i^2 + 1/2 (mp + 3 mb/2) |v|^2``
  (a slender rod about its end, the half forearm at the elbow, the platform),
  ``V = -g La (ma/2 + mb/2) sum sin th_i + g (mp + 3 mb/2) z``.

The reference motion is sympy's reduced Kane ODE (platform coordinates and
speeds independent, arm angles and rates dependent: each closure involves
one arm angle only, so sympy's dependent-speed solve is diagonal), the
reference multipliers sympy's saddle-point solve (``conftest``).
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
from closedchain.examples import delta

#: parameters other than the example's defaults (non-round)
OTHER = {"R": 0.17, "r": 0.043, "La": 0.21, "Lb": 0.44, "ma": 0.23, "mb": 0.13, "mp": 0.29,
         "g": 9.806}
AZ = [0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0]
EZ = np.array([0.0, 0.0, 1.0])


def _radial(i: int) -> np.ndarray:
    return np.array([math.cos(AZ[i]), math.sin(AZ[i]), 0.0])


def hand_vectors(q: np.ndarray, u: np.ndarray, v: dict) -> tuple[list, list]:
    """Forearm vectors ``E_i - P_i`` and their rates (the hand derivation above)."""
    th, p, w, vel = q[:3], q[3:6], u[:3], u[3:6]
    d, dd = [], []
    for i in range(3):
        e = _radial(i)
        E = v["R"] * e + v["La"] * (math.cos(th[i]) * e - math.sin(th[i]) * EZ)
        dE = v["La"] * w[i] * (-math.sin(th[i]) * e - math.cos(th[i]) * EZ)
        d.append(E - (p + v["r"] * e))
        dd.append(dE - vel)
    return d, dd


def hand_closures(q: np.ndarray, u: np.ndarray, v: dict) -> tuple[np.ndarray, np.ndarray]:
    d, dd = hand_vectors(q, u, v)
    c = np.array([di @ di - v["Lb"] ** 2 for di in d])
    dc = np.array([2.0 * di @ ddi for di, ddi in zip(d, dd, strict=True)])
    return c, dc


def hand_energy(q: np.ndarray, u: np.ndarray, v: dict) -> float:
    m_plat = v["mp"] + 1.5 * v["mb"]
    i_arm = (v["ma"] / 3.0 + v["mb"] / 2.0) * v["La"] ** 2
    kin = 0.5 * i_arm * np.sum(u[:3] ** 2) + 0.5 * m_plat * u[3:6] @ u[3:6]
    pot = (-v["g"] * v["La"] * (v["ma"] + v["mb"]) / 2.0 * np.sum(np.sin(q[:3]))
           + v["g"] * m_plat * q[5])
    return float(kin + pot)


def hand_schur(q: np.ndarray, v: dict) -> np.ndarray:
    """``G M^-1 G^T`` by hand: ``M = diag(I_arm x 3, m_platform x 3)``, ``G`` from ``c_i'``."""
    d, dd = hand_vectors(q, np.r_[1.0, 1.0, 1.0, 0.0, 0.0, 0.0], v)
    g = np.zeros((3, 6))
    for i in range(3):
        g[i, i] = 2.0 * d[i] @ dd[i]
        g[i, 3:] = -2.0 * d[i]
    m_inv = np.r_[np.full(3, 1.0 / ((v["ma"] / 3.0 + v["mb"] / 2.0) * v["La"] ** 2)),
                  np.full(3, 1.0 / (v["mp"] + 1.5 * v["mb"]))]
    return g @ np.diag(m_inv) @ g.T


def elbow_sines(q: np.ndarray, v: dict) -> float:
    """The smallest ``|dc_i/dth_i| / (2 La Lb)``: the sine of the angle arm-forearm."""
    d, dd = hand_vectors(q, np.r_[1.0, 1.0, 1.0, 0.0, 0.0, 0.0], v)
    return min(abs(2.0 * di @ ddi) / (2.0 * v["La"] * v["Lb"]) for di, ddi in
               zip(d, dd, strict=True))


def forearm_det(q: np.ndarray, v: dict) -> float:
    """``|det|`` of the unit forearm vectors (0 at the parallel singularity)."""
    return abs(float(np.linalg.det(np.array(hand_vectors(q, np.zeros(6), v)[0]) / v["Lb"])))


def hand_start(p: np.ndarray, vel: np.ndarray, v: dict) -> tuple[np.ndarray, np.ndarray]:
    """A state on N: the arm angles from the module's IK, the arm rates from ``c_i' = 0``."""
    th = delta.inverse_kinematics(p, **v)
    q = np.r_[th, p]
    w = np.empty(3)
    for i in range(3):
        e = _radial(i)
        E = v["R"] * e + v["La"] * (math.cos(th[i]) * e - math.sin(th[i]) * EZ)
        d = E - (p + v["r"] * e)
        dE_dw = v["La"] * (-math.sin(th[i]) * e - math.cos(th[i]) * EZ)
        w[i] = (d @ vel) / (d @ dE_dw)
    return q, np.r_[w, vel]


@pytest.fixture(scope="module")
def mech():
    return delta.mechanism()


@pytest.fixture(scope="module")
def other():
    return delta.mechanism(**OTHER)


@pytest.fixture(scope="module")
def other_start():
    # thrown upwards at 1.1 m/s: the platform rises 5 cm and falls back within 0.3 s
    return hand_start(np.array([0.021, -0.013, -0.40]), np.array([0.08, -0.05, 1.1]), OTHER)


def test_names_and_analysis(mech, other, other_start):
    assert mech.coordinates == ("theta1", "theta2", "theta3", "x", "y", "z")
    assert mech.speeds == ("w1", "w2", "w3", "vx", "vy", "vz")
    assert mech.inputs == ("T1", "T2", "T3")
    assert mech.n_constraints == 3
    q0, u0 = delta.start(mech)
    for m, (q, u) in ((mech, (q0, u0)), (other, other_start)):
        rep = cc.analyze(m, q, u)
        assert rep.regular
        assert rep.cda.manifold_dim == 6  # 12 states - 3 closures - 3 velocity closures
        assert rep.cda.dof == 3
        assert rep.cda.n_redundant_constraints == 0


@pytest.mark.parametrize("values", [{}, OTHER])
def test_inverse_kinematics_closes_the_loops(values, mech, other):
    """Forward check: at the IK angles the hand closures (and closedchain's) vanish."""
    v = {**delta.DEFAULTS, **values}
    m = other if values else mech
    rng = np.random.default_rng(7)
    for p in [np.array([0.0, 0.0, -0.36]), *(np.array([0.0, 0.0, -0.39]) + rng.uniform(
            -0.06, 0.06, 3) for _ in range(5))]:
        th = delta.inverse_kinematics(p, **v)
        q = np.r_[th, p]
        c, _ = hand_closures(q, np.zeros(6), v)
        # c is a difference of squared lengths ~ Lb^2 ~ 0.2 m^2: 1e-13 is rounding only
        assert np.max(np.abs(c)) < 1e-13
        assert np.max(np.abs(m.evaluate("c", q, np.zeros(6)))) < 1e-13
        # the elbow-out branch: every elbow outside its drive axis (cos th > 0)
        assert np.all(np.cos(th) > 0.0)
    with pytest.raises(ValueError, match="out of reach"):
        delta.inverse_kinematics([0.0, 0.0, -1.2], **v)


def test_free_motion_agrees_with_sympy_reduced_kane(other, other_start):
    """Zero torques, gravity, 0.3 s: the motion is sympy's reduced ODE; T + V conserved.

    0.3 s, not longer: without torques the Delta collapses under gravity, and after ~0.32 s
    from this start an arm comes close to folding onto its forearm (the serial singularity
    that sympy's dependent-speed solve divides by).
    """
    q0, u0 = other_start
    c0, dc0 = hand_closures(q0, u0, OTHER)
    assert np.max(np.abs(c0)) < 1e-13 and np.max(np.abs(dc0)) < 1e-13  # on N
    run = cc.simulate(other, duration=0.3, q=q0, u=u0, method="DOP853", rtol=1e-10,
                      atol=1e-12, dt=0.01)
    sys_, ins, consts = delta.system(**OTHER)
    q, u = list(sys_.q), list(sys_.u)
    rhs, states = sympy_reduced_ode(sys_, q[3:], q[:3], u[3:], u[:3], consts, ins)
    assert [str(s.func) for s in states] == ["x", "y", "z", "theta1", "theta2", "theta3",
                                             "vx", "vy", "vz", "w1", "w2", "w3"]
    perm = [3, 4, 5, 0, 1, 2]
    x0 = np.r_[q0[perm], u0[perm]]
    ref = solve_ivp(lambda t, x: rhs(t, x, (0.0, 0.0, 0.0)), (0.0, 0.3), x0, method="DOP853",
                    rtol=1e-12, atol=1e-14, t_eval=run.t)
    assert ref.success
    ref_q, ref_u = ref.y[:6][perm].T, ref.y[6:][perm].T
    # the states move by up to ~0.6 rad and ~1 m/s: both integrations carry errors of the
    # order of their rtol (1e-10, 1e-12) times that, far below 1e-7
    assert np.max(np.abs(run.q - ref_q)) < 1e-7
    assert np.max(np.abs(run.u - ref_u)) < 1e-7
    assert np.max(np.abs(run.q[-1] - q0)) > 1e-2  # it really moved
    # the motion stays in the regular workspace: no arm folds onto its forearm (the sine of
    # the elbow angle, which sympy's dependent-speed solve divides by) and the forearms do
    # not become coplanar
    assert min(elbow_sines(a, OTHER) for a in run.q) > 0.3
    assert min(forearm_det(a, OTHER) for a in run.q) > 0.3
    energy = np.array([hand_energy(a, b, OTHER) for a, b in zip(run.q, run.u, strict=True)])
    # T + V (|E| ~ 2 J, T up to 1.9 J): on N the closed loop is the true dynamics, so T + V
    # changes by the integration error only.  ~50 DOP853 steps (~560 evaluations / 12), each
    # with a local error <= rtol |x| + atol: ~1e-10 on the coordinates (|q| < 1) times
    # |dE/dq| <= m g ~ 5 N, ~1e-9 on the speeds (|u| <= 11) times the momenta <= 0.5; at
    # worst accumulating linearly: 50 (5e-10 + 5e-10) = 5e-8 J, so 1e-7 J
    assert np.ptp(energy) < 1e-7
    # the declared energy is the same function (independent hand formula above)
    assert np.max(np.abs(run.declared["energy"][:, 0] - energy)) < 1e-12


def test_multipliers_agree_with_sympy_saddle_point(other, other_start):
    """With torques acting, closedchain's lambda is the KKT multiplier at states on N."""
    tau = (0.37, -0.21, 0.13)
    q0, u0 = other_start
    run = cc.simulate(other, duration=0.15, q=q0, u=u0, inputs=dict(zip(("T1", "T2", "T3"),
                      tau, strict=True)), method="DOP853", rtol=1e-10, atol=1e-12, dt=0.05)
    sys_, ins, consts = delta.system(**OTHER)
    solve = sympy_saddle_point(sys_, consts, ins)
    for k in range(run.t.size):
        q, u = run.q[k], run.u[k]
        c, dc = hand_closures(q, u, OTHER)
        assert np.max(np.abs(c)) < 1e-11 and np.max(np.abs(dc)) < 1e-10  # on N
        _, lam = solve(q, u, tau)
        # off the KKT solution (c'' = 0) the coupling feedback asks c'' = -50 c' - 625 c, which
        # moves lambda by S^-1 (50 c' + 625 c), S = G M^-1 G^T (hand M and G); plus rounding of
        # the two solves: the KKT matrix has cond ~ 70, so ~1e-14 |lambda|, the compiled
        # closedchain graph a few orders more; 1e-10 (1 + |lambda|) bounds both with margin
        bound = (np.linalg.norm(np.linalg.inv(hand_schur(q, OTHER)), 2)
                 * np.linalg.norm(50.0 * dc + 625.0 * c) + 1e-10 * (1.0 + np.max(np.abs(lam))))
        assert np.max(np.abs(run.constraint_forces[k] - lam)) < bound
    assert np.min(np.abs(run.constraint_forces)) > 0.1  # not trivially zero


def test_inconsistent_start_residuals_follow_double_pole(mech):
    """Perturbed arm angles: every closure obeys c'' + 50 c' + 625 c = 0 from the start."""
    v = dict(delta.DEFAULTS)
    q0, u0 = hand_start(np.array([-0.017, 0.024, -0.42]), np.array([0.03, 0.07, -0.04]), v)
    q0 = q0 + np.array([0.013, -0.021, 0.017, 0.0, 0.0, 0.0])
    c0, dc0 = hand_closures(q0, u0, v)
    assert np.min(np.abs(c0)) > 1e-3
    run = cc.simulate(mech, duration=0.4, q=q0, u=u0, method="DOP853", rtol=1e-10,
                      atol=1e-12, dt=0.005)
    law = double_pole_law(run.t, c0, dc0, 25.0)
    # c0 ~ 5e-3 m^2: the law is exact, the integration error is ~ rtol |x| ~ 1e-10 times the
    # closure's gradient ~ 2 La Lb ~ 0.2 m; 1e-10 m^2 is ~3e-8 of c0
    assert np.max(np.abs(run.residuals - law)) < 1e-10
    # the residuals in the run are the hand closures of its states
    hand = np.array([hand_closures(a, b, v)[0] for a, b in zip(run.q, run.u, strict=True)])
    assert np.max(np.abs(run.residuals - hand)) < 1e-14


def _helix(t: float) -> np.ndarray:
    """The path, written again: radius 0.05 m, from z = -0.41 m up 0.03 m, quintic over 2 s."""
    tau = min(max(t / 2.0, 0.0), 1.0)
    a = 2.0 * math.pi * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    return np.array([0.05 * math.cos(a), 0.05 * math.sin(a), -0.41 + 0.03 * a / (2 * math.pi)])


def test_tracking_run_follows_the_design(tmp_path):
    """main(): the tracking error is (s + 5)^2's solution; the platform ends on the path's end."""
    traj = delta.main(out=tmp_path)
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    head, data = rows[0], np.array(rows[1:], float)
    col = {n: data[:, head.index(n)] for n in head}
    t = col["t"]
    p = np.c_[col["x"], col["y"], col["z"]]
    ref = np.array([_helix(s) for s in t])
    ref_col = np.c_[col["ref_x"], col["ref_y"], col["ref_z"]]
    assert np.max(np.abs(ref_col - ref)) < 1e-14  # the module's closed form is this path
    # independent e0, de0: the start is at rest at OFFSET from the helix's start (0.05, 0, -0.41)
    e0 = p[0] - np.array([0.05, 0.0, -0.41])
    assert np.allclose(e0, delta.OFFSET, atol=1e-15)
    # de0 = v(0) - p_ref'(0), and p_ref'(0) = 0 (rest-to-rest time law)
    de0 = np.array([col["vx"][0], col["vy"][0], col["vz"][0]])
    law = double_pole_law(t, e0, de0, 5.0)
    # the law is exact on N; DOP853 at rtol 1e-9, atol 1e-11 on coordinates ~ 0.5 carries a
    # global error ~ 1e-9 at most; 1e-8 m is 6e-7 of the 1.7 cm offset
    assert np.max(np.abs(p - ref - law)) < 1e-8
    end = np.array([0.05, 0.0, -0.38])
    # at t = 3 s the law leaves |e0| (1 + 15) e^-15 ~ 8e-8 m, plus the 1e-8 above
    bound = np.linalg.norm(e0) * 16.0 * math.exp(-15.0) + 1e-8
    assert t[-1] == pytest.approx(3.0) and np.linalg.norm(p[-1] - end) < bound
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["max_tracking_error"] == pytest.approx(np.max(np.abs(p - ref)), abs=1e-12)
    assert summary["max_tracking_error"] == pytest.approx(max(abs(x) for x in delta.OFFSET))
    assert summary["max_constraint_residual"] < 1e-9
    # the path stays away from singularities (hand formulas): no arm folds onto its forearm
    # (serial: dc_i/dth_i / (2 La Lb) = sine of the elbow angle) and the forearms never become
    # coplanar (parallel: det of the unit forearm vectors)
    v = dict(delta.DEFAULTS)
    assert min(elbow_sines(q, v) for q in traj.q[::50]) > 0.3
    assert min(forearm_det(q, v) for q in traj.q[::50]) > 0.3
