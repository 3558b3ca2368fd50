"""The redundant parallelogram (three parallel cranks) against hand-derived, independent results.

The model (``closedchain.examples.parallelogram``): cranks of length ``L``, mass
``m`` (slender rods, centre at ``L/2``) pinned at ``A1 = (0, 0)``, ``A2 = (d, 0)``,
``A3 = (d/2, h)`` with absolute angles ``q1, q2, q3``; a triangular coupler of mass
``M`` (centroid at ``(d/2, h/3)`` from its first vertex) pinned to the tip of
crank 1 at the relative angle ``q4``; closures "coupler vertex i = tip of crank i"
(i = 2: ``h1, h2``; i = 3: ``h3, h4``); gravity ``-g N.y``; torque ``T`` on crank 1.

The reduced equation on N (derived by hand)
-------------------------------------------
Vertex i of the coupler is at ``L e(q1) + R(q1 + q4) o_i`` (``e(a) = (cos a, sin a)``,
``o_i = A_i - A1``), the tip of crank i at ``A_i + L e(qi)``, so the closure reads
``L (e(q1) - e(qi)) + (R(q1 + q4) - I) o_i = 0``.  The family
``q1 = q2 = q3 = theta, q4 = -theta`` (coupler translating, absolute angle 0)
satisfies it for every ``theta``; it is the assembly branch of the runs here.  With
``phi = q1 + q4`` its Jacobian in ``(q1, qi, phi)`` is ``[L e', -L e', J o_i]``
(``J`` the rotation by 90 deg, ``e' = de/dtheta``).  Its velocity null space:
``L e'(u1 - ui) + u_phi J o_i = 0`` for i = 2, 3; since ``o2`` and ``o3`` are not
parallel (h != 0), at most one ``J o_i`` is parallel to ``e'``, so ``u_phi = 0`` and
``u1 = u2 = u3``: one speed, rank 3 of the four closure equations at *every* theta
(the left null vector is ``(alpha e, beta e)`` with
``alpha e.J o2 + beta e.J o3 = 0``).  With h = 0 both ``J o_i`` are parallel to ``e'``
at ``theta = 0 (mod pi)``: the rank drops to 2 there (the dead centre).

Kinetic energy on N: each crank turns about its pivot, ``(1/2) (m L^2/3) theta'^2``;
the coupler translates with the tip of crank 1, speed ``L theta'``, no rotation:
``(1/2) M L^2 theta'^2``.  So ``T = (1/2) J theta'^2`` with ``J = 3 (m L^2/3) + M L^2``.
Potential: crank centres at heights ``(0, 0, h) + (L/2) sin theta``, the coupler's
centroid at ``L sin theta + h/3``:
``V = g (3 m L/2 + M L) sin theta + g (m h + M h/3)``.  Lagrange, with the drive
torque's virtual work ``T d(q1) = T d theta``:

    J theta'' = -g (3 m L/2 + M L) cos(theta) + T.

Tests
-----
* analysis: one redundant equation, dim N = 2 in 8, one dof, regular, forces not unique;
* motion from rest at 0.61 rad through both dead centres (theta = 0 and -pi) and back
  against the reduced ODE (``solve_ivp`` at rtol 1e-12), with zero and with a
  time-varying torque; residuals (position and velocity level) at the integrator's level;
* energy ``T + V`` of the formula above, conserved, and equal to the declared one;
* the minimum-norm multipliers against ``conftest.sympy_saddle_point`` and the null
  space of ``G^T`` (numpy SVD of the sympy Jacobian);
* an inconsistent start: decay after 0.5 s and the (s + 25)^2 law to first order;
* the dead centre: a fast run through theta = 0 and -pi does not stop; rank 3 there (2 with
  h = 0); the analysis at the dead centre is regular and a run can start there.

The parameters are not the example's defaults (``main()`` is run once with those).
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import double_pole_law, sympy_saddle_point
from scipy.integrate import solve_ivp

import closedchain as cc
from closedchain.examples import parallelogram as pg

P = {"L": 0.37, "d": 0.29, "h": 0.13, "m": 1.13, "M": 0.71, "g": 9.81}
THETA0 = 0.61  # start angle (rad), from rest
DURATION = 1.65  # s: one full swing 0.61 -> -pi - 0.61 -> 0.61 rad takes about 1.55 s
RTOL, ATOL = 1e-10, 1e-12
POLE = 25.0


def reduced_constants(p: dict) -> tuple[float, float]:
    """``(J, K)`` of ``J theta'' = -K cos(theta) + T`` (module text)."""
    big_j = 3 * (p["m"] * p["L"] ** 2 / 3) + p["M"] * p["L"] ** 2
    big_k = p["g"] * (1.5 * p["m"] * p["L"] + p["M"] * p["L"])
    return big_j, big_k


def hand_energy(p: dict, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``T + V`` on N, the formula of the module text (ground pivots at height 0 and h)."""
    big_j, big_k = reduced_constants(p)
    return 0.5 * big_j * omega**2 + big_k * np.sin(theta) + p["g"] * (p["m"] + p["M"] / 3) * p["h"]


def reduced_solution(p: dict, torque, t_eval: np.ndarray, theta0: float = THETA0,
                     omega0: float = 0.0) -> np.ndarray:
    """``theta(t), theta'(t)`` of the reduced ODE, DOP853 at rtol 1e-12 (rows: samples)."""
    big_j, big_k = reduced_constants(p)

    def rhs(t, z):
        return [z[1], (-big_k * math.cos(z[0]) + torque(t)) / big_j]

    sol = solve_ivp(rhs, (0.0, t_eval[-1]), [theta0, omega0], method="DOP853", rtol=1e-12,
                    atol=1e-14, t_eval=t_eval)
    assert sol.success
    return sol.y.T


def drive(t: float) -> float:
    """A time-varying drive torque (N m), for the driven runs."""
    return 0.23 * math.sin(3.1 * t) + 0.11


def no_torque(t: float) -> float:
    return 0.0


@pytest.fixture(scope="module")
def model():
    """The mechanism at P, and sympy's closure Jacobian ``G(q)`` (``c' = G u``, q' = u)."""
    import sympy as sp

    mech = pg.mechanism(**P)
    sys_, inputs, constants = pg.system(**P)
    g_sym = sp.Matrix(sys_.holonomic_constraints).jacobian(sys_.q)
    g_num = g_sym.xreplace({k: sp.Float(v) for k, v in constants.items()})
    g_fun = sp.lambdify([list(sys_.q)], g_num, modules="numpy")

    def jacobian(q: np.ndarray) -> np.ndarray:
        return np.array(g_fun(list(map(float, q))), dtype=float)

    saddle = sympy_saddle_point(sys_, constants, inputs)
    return mech, jacobian, saddle


@pytest.fixture(scope="module")
def runs(model):
    """From rest at THETA0 on N: a free swing and a driven one (rtol 1e-10)."""
    mech = model[0]
    q0, u0 = pg.on_manifold(THETA0)
    out = {}
    for key, torque in (("free", None), ("driven", {"T": drive})):  # None: T = 0, undriven
        out[key] = cc.simulate(mech, duration=DURATION, q=q0, u=u0, inputs=torque,
                               method="DOP853", rtol=RTOL, atol=ATOL, dt=1e-3)
    return out


def test_analysis_redundant_closure(model):
    """One redundant equation of four; dim N = 2 in 8; one dof; forces not unique."""
    mech = model[0]
    assert mech.coordinates == ("q1", "q2", "q3", "q4")
    assert mech.constraints == ("h1", "h2", "h3", "h4")
    # generic states on N, moving (at the dead centre: see the test below)
    for theta, omega in ((THETA0, 0.83), (-1.93, -1.7)):
        q, u = pg.on_manifold(theta, omega)
        rep = cc.analyze(mech, q, u)
        assert rep.regular, rep.text()
        assert rep.cda.n_redundant_constraints == 1
        assert rep.cda.manifold_dim == 2
        assert rep.cda.dof == 1
        d = rep.to_dict()
        assert d["state_dim"] == 8
        assert d["n_redundant_constraints"] == 1
        assert d["constraint_forces_unique"] is False


@pytest.mark.parametrize("theta", [0.0, -0.05, -math.pi])
def test_analysis_and_a_run_start_at_a_dead_centre(model, theta):
    """At theta = 0 (mod pi) the row of h1 in G vanishes: h1 is the redundant equation
    there, yet rank G = 3 (sympy's G, test_dead_centre_regression).  The algorithm
    chooses the independent equations where it analyses (pivoted QR), and the feedback
    chooses them at every evaluation, so the state is regular and a run from it follows
    the reduced ODE."""
    q, u = pg.on_manifold(theta, -1.7)
    rep = cc.analyze(model[0], q, u)
    assert rep.regular and rep.cda.n_redundant_constraints == 1, rep.text()
    run = cc.simulate(model[0], duration=0.3, q=q, u=u, rtol=RTOL, atol=ATOL, dt=0.01)
    big_j, big_k = reduced_constants(P)
    ref = solve_ivp(lambda t, z: [z[1], -big_k * math.cos(z[0]) / big_j], (0.0, 0.3),
                    [theta, -1.7], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=run.t)
    # as in test_motion_matches_reduced_ode: global error ~1e-10 rad over 0.3 s
    np.testing.assert_allclose(run.q[:, 0], ref.y[0], rtol=0, atol=1e-7)


@pytest.mark.parametrize(("key", "torque"), [("free", no_torque), ("driven", drive)])
def test_motion_matches_reduced_ode(model, runs, key, torque):
    """Every angle follows the hand-derived reduced ODE through both dead centres."""
    mech, jacobian, _ = model
    run = runs[key]
    assert run.error is None and run.t[-1] == pytest.approx(DURATION)
    ref = reduced_solution(P, torque, run.t)
    theta, omega = ref[:, 0], ref[:, 1]
    # the run covers what it is meant to: down through theta = 0, past -pi, back through 0
    crossings = np.flatnonzero(np.diff(np.sign(run.q[:, 0])) != 0)
    assert crossings.size >= 2 and run.q[:, 0].min() < -math.pi
    # on N: q1 = q2 = q3 = theta, q4 = -theta (coupler translating).  closedchain at
    # rtol 1e-10 over one large swing has a global error ~1e-9 rad (measured 4e-10); the
    # reference at rtol 1e-12 is 100 times better: 1e-7 rad (and 1e-6 rad/s) leave a
    # margin of ~100
    expected_q = np.column_stack([theta, theta, theta, -theta])
    expected_u = np.column_stack([omega, omega, omega, -omega])
    assert np.max(np.abs(run.q - expected_q)) <= 1e-7
    assert np.max(np.abs(run.u - expected_u)) <= 1e-6
    assert np.allclose(run.inputs[:, 0], [torque(t) for t in run.t], rtol=0, atol=1e-15)
    # residuals: the start is exactly on N and the feedback gives every residual the
    # stable law c'' + 50 c' + 625 c = 0, so residuals never accumulate: they stay at
    # the size of one step's error control, |G| (atol + rtol |x|) with |G| <= 2 L < 1 m/rad
    # and |x| <= 10 (rad, rad/s): 1e-9 m, resp. 1e-9 m/s for G u (measured: 2e-14 m,
    # 3e-12 m/s, round-off of positions ~0.5 m; the bound is what error control ensures)
    bound = 1.0 * (ATOL + RTOL * 10.0)
    assert np.max(np.abs(run.residuals)) <= bound
    vel = np.array([jacobian(q) @ u for q, u in zip(run.q, run.u, strict=True)])
    assert np.max(np.abs(vel)) <= bound


def test_energy_conserved(model, runs):
    """Free swing: T + V of the hand formula is constant and is the declared energy."""
    mech = model[0]
    run = runs["free"]
    e_hand = hand_energy(P, run.q[:, 0], run.u[:, 0])
    e0 = hand_energy(P, np.array([THETA0]), np.array([0.0]))[0]
    scale = max(abs(e0), float(np.max(run.declared["kinetic_energy"])))
    # DOP853 at rtol 1e-10: energy error ~ rtol x (a few) relative; 1e-8 leaves a margin
    assert np.max(np.abs(e_hand - e0)) <= 1e-8 * scale
    # the declared T + V (sympy's bodies, same height datum) is the same function of state
    assert np.max(np.abs(run.declared["energy"][:, 0] - e_hand)) <= 1e-8 * scale
    assert run.energy_drift_rel is not None and run.energy_drift_rel <= 1e-8
    k = 400
    assert mech.evaluate("energy", run.q[k], run.u[k]) == pytest.approx(e_hand[k], rel=1e-12)


def test_minimum_norm_multipliers(model, runs):
    """The constraint forces: G^T lambda unique, lambda the minimum-norm solution."""
    _, jacobian, saddle = model
    run = runs["driven"]
    # a few samples along the driven swing, and the one nearest the dead centre theta = 0
    picks = list(range(0, run.t.size, 330)) + [int(np.argmin(np.abs(run.q[:50, 0])))]
    for k in picks:
        q, u, tau = run.q[k], run.u[k], run.inputs[k]
        lam = run.constraint_forces[k]
        _, lam_ref = saddle(q, u, tau)
        gmat = jacobian(q)
        _, sv, vt = np.linalg.svd(gmat.T)
        assert sv[2] > 1e-2 * sv[0] and sv[3] < 1e-12 * sv[0]  # rank 3, one redundant
        null = vt[3]  # spans the null space of G^T (4 x 4 -> one direction)
        scale = max(np.linalg.norm(lam_ref), 1.0)
        # both are computed in double precision from the same state; the KKT system's
        # condition number (sigma_1 / sigma_3 of G ~ 10, M ~ 10) costs a few digits:
        # 1e-9 relative to |lambda| (~10 N) is ~1e5 round-offs
        # (a) the generalized constraint force G^T lambda (unique)
        assert np.allclose(gmat.T @ lam, gmat.T @ lam_ref, rtol=0, atol=1e-9 * scale)
        # (b) lambda itself: the minimum-norm solution of numpy's lstsq
        assert np.allclose(lam, lam_ref, rtol=0, atol=1e-9 * scale)
        # (c) orthogonal to the null space of G^T (what makes it minimum-norm)
        assert abs(null @ lam) <= 1e-9 * scale
        # and the null direction is a real indeterminacy: lam + s null has the same G^T lam
        assert np.allclose(gmat.T @ (lam + 3.7 * null), gmat.T @ lam, atol=1e-9 * scale)


def _transient(mech, scale: float):
    """A start off N by angles of a few degrees (times ``scale``), held by T* = K cos(theta0).

    With the holding torque the point on N it settles to hardly moves (theta' = O(delta)),
    so the linearisation about ``on_manifold(THETA0)`` holds to second order over the run.
    """
    _, big_k = reduced_constants(P)
    q_star, _ = pg.on_manifold(THETA0)
    dq = scale * np.array([0.0, 0.047, -0.061, 0.073])  # rad: 0, 2.7, -3.5, 4.2 deg
    run = cc.simulate(mech, duration=0.6, q=q_star + dq, u=np.zeros(4),
                      inputs={"T": big_k * math.cos(THETA0)}, method="DOP853", rtol=RTOL,
                      atol=ATOL, dt=1e-3)
    assert run.error is None and not run.consistent_start
    return run, q_star


def test_inconsistent_start_decays(model):
    """Residuals decay after 0.5 s; the independent directions follow (s + 25)^2 to first order.

    What is exact and what is first order: the feedback keeps all four closures' chains
    and chooses three independent ones at each evaluation (pivoting); *those* obey
    ``c'' + 50 c' + 625 c = 0`` exactly.  Near N, ``c = G* dq + O(dq^2)`` with ``G*``
    the rank-3 Jacobian at the point on N: every row of ``G*`` is a combination of the
    three selected ones, so every residual -- and the three components ``U3^T c`` along
    the column space of ``G*`` (numpy SVD of sympy's G) -- follows the law up to
    O(delta^2), while the redundant combination ``w^T c`` (``w`` spanning null G*^T) is
    O(delta^2) itself.  We test exactly that: at least three residuals with independent
    Jacobian rows on the law to integrator precision; the deviation of ``U3^T c`` from
    the law and ``w^T c`` both shrink 16-fold when the perturbation is quartered.
    """
    mech, jacobian, _ = model
    dev, red = {}, {}
    g_star = jacobian(pg.on_manifold(THETA0)[0])
    umat, sv, _ = np.linalg.svd(g_star)
    assert sv[3] < 1e-12 * sv[0]
    u3, w = umat[:, :3], umat[:, 3]
    for scale in (1.0, 0.25):
        run, _ = _transient(mech, scale)
        c, t = run.residuals, run.t
        c0 = c[0]
        dc0 = jacobian(run.q[0]) @ run.u[0]  # = 0: the start is at rest
        # the law from rest: c_j(t) = c_j(0) (1 + 25 t) exp(-25 t) -> 13.5 e^-12.5 = 5.0e-5
        # of |c(0)| at 0.5 s for U3^T c, so |c(0.5)| <= 5.0e-5 |c(0)|_2 to first order; a
        # factor 2 for the second-order terms (relative size O(delta), delta <= 0.073 rad;
        # bounded below: they also decay, each carries a factor off N)
        phi = double_pole_law(np.array([0.5]), np.array([1.0]), np.array([0.0]), POLE)[0, 0]
        late = t >= 0.5
        assert np.max(np.abs(c[late])) <= 2.0 * phi * np.linalg.norm(c0)
        # the selected rows: exact (integration error only, ~1e-9 rad x |G| <= 1 m/rad).
        # The selection is internal; about this one state it does not switch during the
        # transient, so three rows (independent ones) follow the law to that precision
        # and the fourth does not (it deviates at O(delta^2), ~1e-4 m here)
        law_rows = double_pole_law(t, c0, dc0, POLE)
        exact = np.flatnonzero(np.max(np.abs(c - law_rows), axis=0) <= 1e-9)
        assert exact.size >= 3 and np.linalg.matrix_rank(g_star[exact], tol=1e-9) == 3
        # the independent directions, first order; the redundant one, second order
        p = c @ u3
        law = double_pole_law(t, p[0], dc0 @ u3, POLE)
        dev[scale] = np.max(np.abs(p - law))
        red[scale] = np.max(np.abs(c @ w))
        # first order: the deviation relative to |p(0)| is O(delta), here <= 0.073 * scale
        assert dev[scale] <= 0.073 * scale * np.max(np.abs(p[0]))
    # O(delta^2): a ratio 16 when delta is quartered, up to the O(delta^3) remainder
    # (relative O(delta) <= 10 % here, +-3 allows it)
    assert dev[1.0] / dev[0.25] == pytest.approx(16.0, abs=3.0)
    assert red[1.0] / red[0.25] == pytest.approx(16.0, abs=3.0)


def test_dead_centre_regression(model):
    """A run through the dead centres theta = 0 and -pi does not stop.

    With the third pivot on the line A1 A2 the closures lose rank at theta = 0: the
    analysis above shows rank 3 everywhere for h != 0.  Here: the smallest non-zero
    singular value of sympy's G at theta = 0 is far from zero for h = 0.13 m, zero for
    h = 0; and a fast run through theta = 0 and -pi runs to its end on N.
    """
    import sympy as sp

    mech, jacobian, _ = model
    sv = np.linalg.svd(jacobian(pg.on_manifold(0.0)[0]), compute_uv=False)
    assert sv[2] > 0.05 * sv[0] and sv[3] < 1e-12 * sv[0]  # as at generic angles (~0.1)
    sys_, _, constants = pg.system(**{**P, "h": 0.0})
    g_flat = sp.Matrix(sys_.holonomic_constraints).jacobian(sys_.q).xreplace(
        {k: sp.Float(v) for k, v in constants.items()})
    g0 = np.array(g_flat.subs(dict(zip(sys_.q, pg.on_manifold(0.0)[0], strict=True))), float)
    sv0 = np.linalg.svd(g0, compute_uv=False)
    assert sv0[2] < 1e-12 * sv0[0]  # rank 2: the plain parallelogram's dead centre
    # turning fast towards the dead centre, driven: through theta = 0 and -pi in 1.2 s
    # (the start is 0.43 rad away: closer ones are refused by the analysis, see the xfail)
    theta0, omega0 = 0.43, -2.3
    q0, u0 = pg.on_manifold(theta0, omega0)
    run = cc.simulate(mech, duration=1.2, q=q0, u=u0, inputs={"T": drive}, method="DOP853",
                      rtol=RTOL, atol=ATOL, dt=1e-3)
    assert run.error is None and run.t[-1] == pytest.approx(1.2)
    assert run.q[:, 0].min() < -math.pi
    ref = reduced_solution(P, drive, run.t, theta0=theta0, omega0=omega0)
    assert np.max(np.abs(run.q[:, 0] - ref[:, 0])) <= 1e-7  # as in the motion test
    assert np.max(np.abs(run.residuals)) <= 1.0 * (ATOL + RTOL * 10.0)
    assert np.all(np.isfinite(run.health)) and run.health.min() > 0.0


def test_main_writes_the_default_run(tmp_path, capsys):
    """``main(out)`` with the example's defaults: the CSV follows the reduced ODE."""
    traj = pg.main(out=tmp_path)
    assert "rhs evaluations" in capsys.readouterr().out
    with open(tmp_path / "trajectory.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    q = np.array([[float(r[f"q{i}"]) for i in range(1, 5)] for r in rows])
    assert t[-1] == pytest.approx(pg.DURATION)
    ref = reduced_solution(pg.DEFAULTS, pg.crank_torque, t, theta0=pg.THETA0)
    theta = ref[:, 0]
    # the default run is at rtol 1e-9: global error ~1e-8 rad, 1e-6 rad is a margin of 100
    assert np.max(np.abs(q - np.column_stack([theta, theta, theta, -theta]))) <= 1e-6
    assert q[:, 0].min() < -math.pi  # through both dead centres
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["n_samples"] == t.size
    assert summary["max_constraint_residual"] <= 1e-9  # |G| (atol + rtol |x|), as above
    assert traj.t.size == t.size
